//! Helpers shared by the integration tests: run the real `hil` binary, give every test its
//! own instance name, and check that nothing is left behind.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

/// The `hil` binary under test.
pub fn hil() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hil"))
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A unique instance name for this test (distinct across parallel tests and test binaries).
pub fn instance(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        tag,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A fresh scratch folder for this test, removed with everything in it when the value is
/// dropped (also when the test fails), so that test runs do not fill the disk.
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Scratch {
    /// The folder, kept after the value is gone (for results shared by several tests).
    pub fn keep(self) -> PathBuf {
        let d = self.0.clone();
        std::mem::forget(self);
        d
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::env::var_os("HIL_KEEP_SCRATCH").is_none() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh scratch folder for this test (see [`Scratch`]; `HIL_KEEP_SCRATCH=1` keeps it).
pub fn scratch(tag: &str) -> Scratch {
    let d = std::env::temp_dir().join("hil-tests").join(instance(tag));
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// `run graphs/quickstart.ron --mode MODE --LEN VALUE --instance INST --trace TRACE`.
pub fn quickstart(mode: &str, len: &str, value: &str, inst: &str, trace: &Path) -> Vec<String> {
    [
        "run",
        "graphs/quickstart.ron",
        "--mode",
        mode,
        &format!("--{len}"),
        value,
        "--instance",
        inst,
        "--trace",
        trace.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec()
}

/// A lockstep quickstart run in the background that goes on until it is stopped (for the
/// live commands: status, swap, set, scope).
pub fn spawn_endless(inst: &str, trace: &Path) -> std::process::Child {
    spawn(&quickstart("lockstep", "cycles", "100000000", inst, trace))
}

/// Waits up to 60 s until every node of `inst` is active; its `hil status --json`.
pub fn wait_running(inst: &str) -> serde_json::Value {
    wait_for(
        &format!("instance {inst} coming up"),
        std::time::Duration::from_secs(60),
        || {
            try_status(inst).filter(|s| {
                s["nodes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .all(|n| n["state"] == "active")
            })
        },
    )
}

/// `hil status --instance INST --json` of a running instance.
pub fn status(inst: &str) -> serde_json::Value {
    let o = run(&["status", "--instance", inst, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_str(&stdout(&o)).expect("status is JSON")
}

/// The entry of `name` in a status, the active generation's (not a shadow).
pub fn node<'a>(s: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["name"] == name && n["state"] != "shadow")
        .unwrap_or_else(|| panic!("no node {name} in {s}"))
}

/// `hil stop` on `inst`, then the run's output.
pub fn stop(inst: &str, child: std::process::Child) -> Output {
    let o = run(&["stop", "--instance", inst]);
    assert!(o.status.success(), "stop failed: {}", stderr(&o));
    child.wait_with_output().unwrap()
}

/// `hil status --instance INST --json`, or `None` while the instance does not answer.
pub fn try_status(inst: &str) -> Option<serde_json::Value> {
    let o = run(&["status", "--instance", inst, "--json"]);
    o.status
        .success()
        .then(|| serde_json::from_str(&stdout(&o)).expect("status is JSON"))
}

/// Polls `probe` every 20 ms until it gives a value; fails the test naming `what` after
/// `limit` (a limit that only a real hang reaches, not a figure of the machine).
pub fn wait_for<T>(
    what: &str,
    limit: std::time::Duration,
    mut probe: impl FnMut() -> Option<T>,
) -> T {
    let until = std::time::Instant::now() + limit;
    loop {
        if let Some(v) = probe() {
            return v;
        }
        assert!(
            std::time::Instant::now() < until,
            "{what}: not within {limit:?}"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Waits (up to 60 s) until `hil status` of `inst` reports cycle `cycle` or later; that
/// status.
pub fn wait_cycles(inst: &str, cycle: u64) -> serde_json::Value {
    wait_for(
        &format!("{inst} reaching cycle {cycle}"),
        std::time::Duration::from_secs(60),
        || try_status(inst).filter(|s| s["cycle"].as_u64().unwrap_or(0) >= cycle),
    )
}

/// Waits until `inst` has run `n` more cycles than now (see [`wait_cycles`]).
pub fn wait_more_cycles(inst: &str, n: u64) -> serde_json::Value {
    let now = wait_for(
        &format!("{inst} answering"),
        std::time::Duration::from_secs(60),
        || try_status(inst),
    );
    wait_cycles(inst, now["cycle"].as_u64().unwrap_or(0) + n)
}

/// The iceoryx2 files of `inst` now, sorted.
pub fn files_of(inst: &str) -> Vec<String> {
    let mut v = hil_runtime::bus::leftovers(inst);
    v.sort();
    v
}

/// Waits (up to 30 s) until the iceoryx2 files of `inst` are `before` again: an observer
/// that left (`what`) took its files with it, and the run's publishers have dropped their
/// connections to its subscribers, which they do when they next look (a loaded machine
/// may hold them back for a while). Fails naming the files that differ.
pub fn wait_files_back(inst: &str, before: &[String], what: &str) {
    let until = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let now = files_of(inst);
        if now == before {
            return;
        }
        if std::time::Instant::now() > until {
            let added: Vec<_> = now.iter().filter(|f| !before.contains(f)).collect();
            let gone: Vec<_> = before.iter().filter(|f| !now.contains(f)).collect();
            panic!("{what} left iceoryx2 files behind: added {added:?}, removed {gone:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Waits until `subscriptions` publishers of `inst` have connected to a new subscriber
/// (iceoryx2 makes one `.connection` file per publisher–subscriber pair): the data flows.
pub fn wait_attached(inst: &str, before: &[String], subscriptions: usize) {
    wait_for(
        &format!("{subscriptions} new subscriptions to {inst}"),
        std::time::Duration::from_secs(60),
        || {
            let new = files_of(inst)
                .iter()
                .filter(|f| f.ends_with(".connection") && !before.contains(f))
                .count();
            (new >= subscriptions).then_some(())
        },
    )
}

/// Starts `hil` with `args` in the background, its output piped; a failing test ends it
/// ([`track`]).
pub fn spawn(args: &[String]) -> std::process::Child {
    let child = hil()
        .args(args)
        .current_dir(root())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("hil starts");
    track(&child);
    child
}

/// Starts `hil run GRAPH --instance INST --summary-json JSON` in the background ([`spawn`]).
pub fn spawn_run(graph: &Path, inst: &str, json: &Path) -> std::process::Child {
    spawn(&[
        "run".into(),
        graph.display().to_string(),
        "--instance".into(),
        inst.to_string(),
        "--summary-json".into(),
        json.display().to_string(),
    ])
}

thread_local! {
    /// Processes this test thread started in the background.
    static STARTED: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Makes a failing test end `child` as a user would (SIGTERM: the supervisor stops its
/// nodes and removes its iceoryx2 resources; SIGKILL after 5 s), so that an assertion that
/// fails while a run is up leaves nothing behind for the next tests.
pub fn track(child: &std::process::Child) {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            default(info);
            let pids = STARTED.with(|s| std::mem::take(&mut *s.borrow_mut()));
            end_children(&pids);
        }));
    });
    STARTED.with(|s| s.borrow_mut().push(child.id()));
}

/// Whether `pid` is a live (not yet exited) child of this test process.
fn live_child(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // pid (comm) state ppid ...: the fields after the command's closing parenthesis.
    let rest: Vec<&str> = stat
        .rsplit_once(')')
        .map_or("", |r| r.1)
        .split_whitespace()
        .collect();
    rest.first().is_some_and(|st| *st != "Z")
        && rest.get(1).and_then(|p| p.parse::<u32>().ok()) == Some(std::process::id())
}

/// SIGTERM to the live ones of `pids`, SIGKILL to those still there after 5 s.
fn end_children(pids: &[u32]) {
    let live: Vec<u32> = pids.iter().copied().filter(|&p| live_child(p)).collect();
    for &p in &live {
        unsafe { libc::kill(p as i32, libc::SIGTERM) };
    }
    let until = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while live.iter().any(|&p| live_child(p)) && std::time::Instant::now() < until {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    for &p in &live {
        if live_child(p) {
            unsafe { libc::kill(p as i32, libc::SIGKILL) };
        }
    }
}

/// Runs `hil` with `args` (owned strings) and returns its output.
pub fn run_owned(args: &[String]) -> Output {
    hil()
        .args(args)
        .current_dir(root())
        .output()
        .expect("hil runs")
}

/// Runs `hil run GRAPH --instance INST --summary-json JSON` and returns its output.
pub fn run_with_summary(graph: &Path, inst: &str, json: &Path) -> Output {
    run(&[
        "run",
        graph.to_str().unwrap(),
        "--instance",
        inst,
        "--summary-json",
        json.to_str().unwrap(),
    ])
}

/// Runs `hil` with `args` and returns its output.
pub fn run(args: &[&str]) -> Output {
    hil()
        .args(args)
        .current_dir(root())
        .output()
        .expect("hil runs")
}

/// Text of stderr.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Text of stdout.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Processes whose environment names `instance` (children of a run).
pub fn processes_of(instance: &str) -> Vec<u32> {
    let needle = format!("HIL_INSTANCE={instance}");
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if let Ok(env) = std::fs::read(e.path().join("environ"))
            && env.split(|&b| b == 0).any(|v| v == needle.as_bytes())
        {
            out.push(pid);
        }
    }
    out
}

/// Asserts that no process and no iceoryx2 file of `instance` remains.
pub fn assert_clean(instance: &str) {
    let procs = processes_of(instance);
    assert!(
        procs.is_empty(),
        "processes of instance {instance} remain: {procs:?}"
    );
    let files = hil_runtime::bus::leftovers(instance);
    assert!(
        files.is_empty(),
        "iceoryx2 files of instance {instance} remain: {files:?}"
    );
}

/// A CSV trace: header and rows as strings.
pub struct Trace {
    /// Column names.
    pub header: Vec<String>,
    /// Rows of cells.
    pub rows: Vec<Vec<String>>,
}

impl Trace {
    /// Reads a trace written by the recorder.
    pub fn read(path: &Path) -> Trace {
        let text =
            std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut lines = text.lines();
        let header = lines
            .next()
            .expect("header")
            .split(',')
            .map(String::from)
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(String::from).collect())
            .collect();
        Trace { header, rows }
    }

    /// Index of column `name`.
    pub fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// Column `name` as numbers.
    pub fn values(&self, name: &str) -> Vec<f64> {
        let c = self.col(name);
        self.rows.iter().map(|r| r[c].parse().unwrap()).collect()
    }

    /// Cycles (column `cycle`) where column `name` is 1.
    pub fn cycles_where(&self, name: &str) -> Vec<u64> {
        let c = self.col(name);
        let k = self.col("cycle");
        self.rows
            .iter()
            .filter(|r| r[c].parse::<f64>() == Ok(1.0))
            .map(|r| r[k].parse().unwrap())
            .collect()
    }

    /// The signal columns: everything but flags and generations.
    pub fn signal_columns(&self) -> Vec<usize> {
        (0..self.header.len())
            .filter(|&i| {
                !self.header[i].starts_with("flags.") && !self.header[i].starts_with("gen.")
            })
            .collect()
    }
}

/// Cycles after the last row of trace cycles `cycles` in a run the summary `s` says ran
/// `s["cycles"]`: a stall at the very end skips them with no row after it.
pub fn skipped_tail(cycles: &[u64], s: &serde_json::Value) -> u64 {
    let total = s["cycles"].as_u64().unwrap();
    cycles
        .last()
        .map_or(total, |&last| total.saturating_sub(last + 1))
}

/// Rows of `t` by cycle number, and a check that the trace holds every cycle that ran:
/// the cycle column rises by one from row to row, apart from the cycles a stall skipped
/// (`skipped_cycles` of the summary `s`: the gaps and a skipped tail at the end).
pub fn rows_by_cycle(t: &Trace, s: &serde_json::Value) -> std::collections::BTreeMap<u64, usize> {
    let cycles: Vec<u64> = t.values("cycle").iter().map(|&c| c as u64).collect();
    let skipped = s["skipped_cycles"].as_u64().unwrap_or(0);
    assert!(cycles.windows(2).all(|w| w[1] > w[0]), "cycles rise");
    let gaps: u64 = cycles.windows(2).map(|w| w[1] - w[0] - 1).sum();
    let tail = skipped_tail(&cycles, s);
    assert_eq!(
        gaps + tail,
        skipped,
        "the only gaps are the skipped cycles (tail {tail})"
    );
    assert_eq!(
        cycles.len() as u64,
        s["cycles"].as_u64().unwrap() - skipped,
        "a row for every cycle run"
    );
    cycles
        .into_iter()
        .enumerate()
        .map(|(i, c)| (c, i))
        .collect()
}

/// The summary JSON a run wrote.
pub fn summary(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("summary written"))
        .expect("summary is JSON")
}

/// Serialises the tests that measure wall-clock behaviour, so that they do not disturb each
/// other on a 2-core machine.
/// It also flushes dirty pages first (traces written by earlier tests), so that their
/// write-back does not run during the measurement.
pub fn realtime_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let guard = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    // SAFETY: sync has no preconditions.
    unsafe { libc::sync() };
    guard
}

/// Writes a graph file into `dir`, with `@ROOT@` replaced by the repository root.
pub fn write_graph(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text.replace("@ROOT@", &root().display().to_string())).unwrap();
    p
}

/// Runs `graph` (a rig stepped for 1000 cycles with a gain node `gain` on ω₁) and checks
/// that `gain.out.y` is 2·ω₁ of the same cycle, bit for bit (doubling is exact).
pub fn gain_node_doubles_omega1(graph: &str, tag: &str) {
    let dir = scratch(tag);
    let inst = instance(tag);
    let trace = dir.join(format!("{tag}.csv"));
    let o = run(&[
        "run",
        graph,
        "--instance",
        &inst,
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&inst);
    let t = Trace::read(&trace);
    let w = t.values("rig.sensors.omega1");
    let y = t.values("gain.out.y");
    assert_eq!(w.len(), 1000);
    for (k, (w, y)) in w.iter().zip(&y).enumerate() {
        assert_eq!(*y, 2.0 * w, "cycle {k}");
    }
    assert!(w.last().unwrap().abs() > 1.0, "the step moved the rig");
}
