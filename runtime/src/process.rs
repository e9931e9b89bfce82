//! Child processes of a run: how the supervisor starts them, what they inherit, and how
//! they are stopped. Every child dies with its supervisor (PR_SET_PDEATHSIG), so no run
//! leaves orphans even when the supervisor is killed.

use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// Environment variables through which a child learns its place in the run.
pub mod env {
    /// Instance name.
    pub const INSTANCE: &str = "HIL_INSTANCE";
    /// The resolved graph the supervisor runs (RON, written for its children).
    pub const GRAPH: &str = "HIL_GRAPH";
    /// The node's name in the graph.
    pub const NODE: &str = "HIL_NODE";
    /// The process's generation.
    pub const GENERATION: &str = "HIL_GENERATION";
    /// Override of the trace path (recorder).
    pub const TRACE: &str = "HIL_TRACE";
    /// PID of the supervisor.
    pub const SUPERVISOR_PID: &str = "HIL_SUPERVISOR_PID";
    /// First cycle a process started for a swap or a restart takes part in.
    pub const FIRST_CYCLE: &str = "HIL_FIRST_CYCLE";
    /// A RON file with the node's entry for this process, replacing the graph's (a swap).
    pub const NODE_INFO: &str = "HIL_NODE_INFO";
    /// Set for a swap's new process: until the switch it runs in shadow, computing every
    /// cycle from its first with that cycle's own input frames (or it ends).
    pub const SHADOW: &str = "HIL_SHADOW";
    /// Set for a standby process: it opens its node's ports and waits for an
    /// [`Order`](crate::frame::Order) instead of running generation `HIL_GENERATION`.
    pub const STANDBY: &str = "HIL_STANDBY";
}

/// Makes the calling process receive SIGTERM when its parent dies; returns false when the
/// parent is already gone.
pub fn die_with_parent(expected_parent: Option<u32>) -> bool {
    // SAFETY: prctl with PR_SET_PDEATHSIG and a signal number has no memory effects.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) };
    match expected_parent {
        // SAFETY: getppid has no preconditions.
        Some(pid) => (unsafe { libc::getppid() }) as u32 == pid,
        None => true,
    }
}

/// Whether the supervisor with `pid` is still our parent.
pub fn parent_alive(pid: u32) -> bool {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() as u32 == pid }
}

/// A started child with its node name.
pub struct ChildProc {
    /// Node name.
    pub name: String,
    /// Instance it runs in.
    pub instance: String,
    /// Its generation.
    pub generation: u32,
    /// The process.
    pub child: Child,
    /// Exit status once reaped.
    pub status: Option<std::process::ExitStatus>,
    /// When it was started.
    pub started: Instant,
    /// Its exit has been dealt with (or was expected: a retired generation).
    pub settled: bool,
}

impl ChildProc {
    /// Starts `cmd` as the process of node `name`, generation `generation`, of `instance`;
    /// `death_signal`: set its parent-death signal between fork and exec (a program that
    /// does not call [`die_with_parent`] itself). Without it the standard library starts
    /// the process with posix_spawn (vfork), which does not copy the caller's page tables.
    pub fn spawn(
        instance: &str,
        name: &str,
        generation: u32,
        mut cmd: Command,
        death_signal: bool,
    ) -> std::io::Result<ChildProc> {
        use std::os::unix::process::CommandExt;
        if death_signal {
            // SAFETY: the pre-exec hook only calls async-signal-safe prctl.
            unsafe {
                cmd.pre_exec(|| {
                    libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                    Ok(())
                });
            }
        }
        Ok(ChildProc {
            name: name.to_string(),
            instance: instance.to_string(),
            generation,
            child: cmd.spawn()?,
            status: None,
            started: Instant::now(),
            settled: false,
        })
    }

    /// Reaps the child if it has exited; returns its status then.
    pub fn poll(&mut self) -> Option<std::process::ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    /// Lowers the process's scheduling weight to the least (nice 19), so that its exit —
    /// tearing down its mappings takes about a millisecond of CPU — yields to the processes
    /// that keep the deadlines (raising a child's nice value needs no privilege).
    pub fn deprioritize(&mut self) {
        if self.poll().is_none() {
            // SAFETY: setpriority with a PID we own and have not reaped.
            unsafe { libc::setpriority(libc::PRIO_PROCESS, self.child.id(), 19) };
        }
    }

    /// Sends a signal (no effect once reaped).
    pub fn signal(&mut self, sig: i32) {
        if self.poll().is_none() {
            // SAFETY: kill with a PID we own and have not reaped.
            unsafe { libc::kill(self.child.id() as i32, sig) };
        }
    }
}

/// Why node `name` (generation `generation`) of `instance` failed: the cause it left, or a
/// pointer to its stderr.
pub fn failure_cause(instance: &str, name: &str, generation: u32) -> String {
    crate::instance::take_failure(instance, name, generation)
        .unwrap_or_else(|| "see its error above".into())
}

/// How a child ended: its status, and the cause it left if it left one ("exited
/// unexpectedly (exit status: 1): cause", "exited unexpectedly (signal: 9 (SIGKILL))").
pub fn describe_exit(c: &ChildProc, st: std::process::ExitStatus) -> String {
    match crate::instance::take_failure(&c.instance, &c.name, c.generation) {
        Some(cause) => format!("exited unexpectedly ({st}): {cause}"),
        None => format!("exited unexpectedly ({st})"),
    }
}

/// The first child that has exited, described ("node `x` exited unexpectedly ...").
pub fn first_exited(children: &mut [ChildProc]) -> Option<String> {
    children.iter_mut().find_map(|c| {
        c.poll()
            .map(|st| format!("node `{}` {}", c.name, describe_exit(c, st)))
    })
}

/// Waits up to `grace` for every child to exit, then kills the rest; reaps all.
pub fn stop_all(children: &mut [ChildProc], grace: Duration) {
    let until = Instant::now() + grace;
    while Instant::now() < until && children.iter_mut().any(|c| c.poll().is_none()) {
        std::thread::sleep(Duration::from_millis(2));
    }
    for c in children.iter_mut() {
        if c.poll().is_none() {
            c.signal(libc::SIGKILL);
            c.status = c.child.wait().ok();
        }
    }
}

/// Waits up to `grace` for plain children to exit, then kills the rest; reaps all.
pub fn reap(children: &mut [Child], grace: Duration) {
    let until = Instant::now() + grace;
    while Instant::now() < until
        && children
            .iter_mut()
            .any(|c| c.try_wait().ok().flatten().is_none())
    {
        std::thread::sleep(Duration::from_millis(2));
    }
    for c in children.iter_mut() {
        if c.try_wait().ok().flatten().is_none() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
