//! Real-time setup of a process: SCHED_FIFO priority, CPU affinity, locked memory. Opt-in
//! from the graph; where the system does not permit it, one clear warning and the run goes on.

use crate::graph::RealtimeSetup;

/// Applies `setup` to the calling process; returns the warnings (empty when all applied).
pub fn apply(setup: &RealtimeSetup) -> Vec<String> {
    let mut warnings = Vec::new();
    // SAFETY: plain syscalls on the calling process with valid arguments.
    unsafe {
        if setup.lock_memory && libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) != 0 {
            warnings.push(format!("mlockall: {}", std::io::Error::last_os_error()));
        }
        if !setup.cpus.is_empty() {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in &setup.cpus {
                libc::CPU_SET(c, &mut set);
            }
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                warnings.push(format!(
                    "CPU affinity {:?}: {}",
                    setup.cpus,
                    std::io::Error::last_os_error()
                ));
            }
        }
        let param = libc::sched_param {
            sched_priority: setup.priority,
        };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) != 0 {
            warnings.push(format!(
                "SCHED_FIFO priority {}: {}",
                setup.priority,
                std::io::Error::last_os_error()
            ));
        }
    }
    warnings
}

/// What `setup` asks for, in words: "SCHED_FIFO priority 50, CPUs [1], memory locked".
pub fn describe(setup: &RealtimeSetup) -> String {
    let mut s = format!("SCHED_FIFO priority {}", setup.priority);
    if !setup.cpus.is_empty() {
        s += &format!(", CPUs {:?}", setup.cpus);
    }
    if setup.lock_memory {
        s += ", memory locked";
    }
    s + " (applied to every process of the run)"
}
