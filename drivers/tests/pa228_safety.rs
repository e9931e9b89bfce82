//! Zero current on every exit path, in real processes: SIGTERM, the supervisor killed with
//! SIGKILL (its driver gets SIGTERM from `PR_SET_PDEATHSIG`, as the runtime sets it up), a
//! driver whose main loop stalls (the dead-man thread), a panic in another thread and a
//! panic in the main thread.
//!
//! The driver processes are this test binary run again with `PA228_CHILD` set: the test
//! `child_entry` then plays the scenario and exits.

mod common;
use common::*;
use hil_drivers::pa228::Pa228Io;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// Runs this binary as a child in `mode` on the fake tree at `root`; its output goes to
/// `root/MODE.log` (see [`log`]).
fn child(mode: &str, root: &Path) -> Command {
    let mut c = Command::new(std::env::current_exe().unwrap());
    let log = std::fs::File::create(root.join(format!("{mode}.log"))).unwrap();
    c.args(["--exact", "child_entry", "--nocapture", "--test-threads=1"])
        .env("PA228_CHILD", mode)
        .env("PA228_ROOT", root)
        .stdout(log.try_clone().unwrap())
        .stderr(log);
    c
}

/// What the child in `mode` printed.
fn log(t: &Tree, mode: &str) -> String {
    std::fs::read_to_string(t.path(&format!("{mode}.log"))).unwrap_or_default()
}

/// Waits for the child to exit (killing it after `secs`); its exit code.
fn reap(mut ch: Child, secs: f64) -> Option<i32> {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    loop {
        if let Some(s) = ch.try_wait().unwrap() {
            return s.code();
        }
        if Instant::now() > end {
            let _ = ch.kill();
            let _ = ch.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn kill(pid: i32, sig: i32) {
    // SAFETY: kill has no memory effects.
    unsafe { libc::kill(pid, sig) };
}

/// The value of the DAC file `rel` under `root`.
fn code(root: &Path, rel: &str) -> i64 {
    let text = std::fs::read_to_string(root.join(rel)).unwrap();
    text.lines().next().unwrap().parse().unwrap()
}

/// Both DAC channels at the zero-current code (32768 for the example's 0 V offset).
fn at_zero(root: &Path) -> bool {
    code(root, DAC0) == 32768 && code(root, DAC1) == 32768
}

/// The child has opened the rig and drives both channels.
fn driving(root: &Path) -> bool {
    root.join("ready").exists() && code(root, DAC0) != 32768 && code(root, DAC1) != 32768
}

#[test]
fn sigterm_zeroes_and_latches() {
    let t = Tree::new("sigterm");
    hardware_example(&t, "0");
    let ch = child("loop", &t.root).spawn().unwrap();
    let pid = ch.id() as i32;
    assert!(wait_for(20.0, || driving(&t.root)), "{}", log(&t, "loop"));
    kill(pid, libc::SIGTERM);
    assert_eq!(
        reap(ch, 10.0),
        Some(0),
        "the driver exits by itself on SIGTERM"
    );
    assert!(at_zero(&t.root));
    assert_eq!(
        t.value("stopped"),
        "latched",
        "commands after SIGTERM wrote zero"
    );
}

#[test]
fn the_supervisor_killed_with_sigkill_leaves_zero() {
    let t = Tree::new("sigkill-sup");
    hardware_example(&t, "0");
    // Orphans come back to this process, so that the driver can be reaped here.
    // SAFETY: prctl with PR_SET_CHILD_SUBREAPER has no memory effects.
    unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1) };
    let sup = child("supervisor", &t.root).spawn().unwrap();
    assert!(wait_for(20.0, || driving(&t.root)), "{}", log(&t, "loop"));
    let driver: i32 = t.value("driver.pid").parse().unwrap();
    kill(sup.id() as i32, libc::SIGKILL);
    assert_eq!(reap(sup, 10.0), None, "killed by a signal: no exit code");
    assert!(
        wait_for(10.0, || at_zero(&t.root)),
        "DACs at {} and {}",
        t.int(DAC0),
        t.int(DAC1)
    );
    // The driver stops by itself; reap it (it is this process's child now).
    let mut status = 0;
    let gone = wait_for(10.0, || {
        // SAFETY: waitpid on a pid with WNOHANG writes only `status`.
        unsafe { libc::waitpid(driver, &mut status, libc::WNOHANG) == driver }
    });
    if !gone {
        kill(driver, libc::SIGKILL);
        // SAFETY: as above, blocking.
        unsafe { libc::waitpid(driver, &mut status, 0) };
    }
    assert!(gone, "the driver did not stop after its supervisor died");
    assert!(at_zero(&t.root));
}

#[test]
fn a_stalled_driver_is_zeroed_by_the_deadman() {
    let t = Tree::new("stall");
    hardware_example(&t, "0");
    let ch = child("stall", &t.root).spawn().unwrap();
    assert!(wait_for(20.0, || driving(&t.root)), "{}", log(&t, "stall"));
    // watchdog 0.05 s: zero well within a second although the main thread never returns.
    assert!(wait_for(2.0, || at_zero(&t.root)));
    let pid = ch.id() as i32;
    kill(pid, libc::SIGKILL);
    let _ = reap(ch, 10.0);
}

#[test]
fn a_panic_in_another_thread_zeroes_and_latches() {
    let t = Tree::new("panic-thread");
    hardware_example(&t, "0");
    let ch = child("panic_thread", &t.root).spawn().unwrap();
    assert_eq!(reap(ch, 20.0), Some(0), "{}", log(&t, "panic_thread"));
    assert_eq!(t.value("after_panic"), "zero latched");
    assert!(at_zero(&t.root));
}

#[test]
fn a_panic_in_the_main_thread_leaves_zero() {
    let t = Tree::new("panic-main");
    hardware_example(&t, "0");
    let ch = child("panic_main", &t.root).spawn().unwrap();
    let code = reap(ch, 20.0);
    let out = log(&t, "panic_main");
    assert!(
        code.is_some_and(|c| c != 0),
        "the panic fails the process: {code:?} {out}"
    );
    assert!(out.contains("the driver's main loop fails"), "{out}");
    assert!(t.path("ready").exists());
    assert!(at_zero(&t.root));
}

/// The driver side of the scenarios (does nothing in a normal test run).
#[test]
fn child_entry() {
    let Ok(mode) = std::env::var("PA228_CHILD") else {
        return;
    };
    let root = std::path::PathBuf::from(std::env::var("PA228_ROOT").unwrap());
    let ready = || std::fs::write(root.join("ready"), "1").unwrap();
    if mode == "supervisor" {
        let mut driver = child("loop", &root);
        // SAFETY: prctl in the forked child before exec, as the runtime does.
        unsafe {
            driver.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let mut d = driver.spawn().unwrap();
        std::fs::write(root.join("driver.pid"), d.id().to_string()).unwrap();
        // The test kills this process with SIGKILL while the driver runs.
        let _ = d.wait();
        std::process::exit(0);
    }
    let mut io = Pa228Io::open(&example(), &root, 1e-3).unwrap();
    io.actuate(1.0, 1.0).unwrap();
    ready();
    match mode.as_str() {
        "loop" => {
            // A driver loop: command every millisecond until a signal asks to stop.
            let mut zeroed = false;
            let deadline = Instant::now() + Duration::from_secs(60);
            while !io.stop_requested() && Instant::now() < deadline {
                io.actuate(1.0, 1.0).unwrap();
                std::thread::sleep(Duration::from_millis(1));
            }
            if io.stop_requested() {
                zeroed = io.actuate(1.0, 1.0).unwrap().zeroed;
            }
            std::fs::write(
                root.join("stopped"),
                if zeroed { "latched" } else { "driving" },
            )
            .unwrap();
            drop(io);
            std::process::exit(0);
        }
        "stall" => loop {
            std::thread::sleep(Duration::from_secs(1));
        },
        "panic_thread" => {
            let _ = std::thread::spawn(|| panic!("a thread of the driver fails")).join();
            let zero = at_zero(&root);
            let latched = io.actuate(1.0, 1.0).unwrap().zeroed && at_zero(&root);
            let verdict = if zero && latched {
                "zero latched"
            } else {
                "still driving"
            };
            std::fs::write(root.join("after_panic"), verdict).unwrap();
            std::mem::forget(io);
            std::process::exit(0);
        }
        "panic_main" => panic!("the driver's main loop fails"),
        m => panic!("unknown child mode {m}"),
    }
}
