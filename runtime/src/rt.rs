//! Real-time setup of a process: SCHED_FIFO priority, CPU affinity, locked memory. Opt-in
//! from the graph; where the system does not permit it, one clear warning and the run goes on.

use crate::graph::RealtimeSetup;

/// Applies `setup` to the calling process; returns the warnings (empty when all applied).
pub fn apply(setup: &RealtimeSetup) -> Vec<String> {
    apply_for(setup, None)
}

/// Applies `setup` to the calling process of node `node` (its own CPUs where `node_cpus`
/// names it); returns the warnings.
pub fn apply_for(setup: &RealtimeSetup, node: Option<&str>) -> Vec<String> {
    let cpus = setup.cpus_of(node);
    let mut warnings = Vec::new();
    // SAFETY: plain syscalls on the calling process with valid arguments.
    unsafe {
        if setup.lock_memory && libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) != 0 {
            warnings.push(format!("mlockall: {}", std::io::Error::last_os_error()));
        }
        if !cpus.is_empty() {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in cpus {
                libc::CPU_SET(c, &mut set);
            }
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                warnings.push(format!(
                    "CPU affinity {cpus:?}: {}",
                    std::io::Error::last_os_error()
                ));
            }
        }
        if let Some(priority) = setup.priority {
            let param = libc::sched_param {
                sched_priority: priority,
            };
            if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) != 0 {
                warnings.push(format!(
                    "SCHED_FIFO priority {priority}: {}",
                    std::io::Error::last_os_error()
                ));
            }
        }
    }
    if setup.lock_memory {
        prefault_stack();
    }
    warnings
}

/// Stack the cycle path may use, faulted in (and, under `mlockall`, locked) at start-up.
pub const PREFAULT_STACK: usize = 256 * 1024;

/// Touches [`PREFAULT_STACK`] bytes of the calling thread's stack, so that no page fault
/// waits for the first deep call of a cycle.
#[inline(never)]
fn prefault_stack() {
    let mut block = [0u8; PREFAULT_STACK];
    for i in (0..PREFAULT_STACK).step_by(4096) {
        // SAFETY: a volatile write inside the array, so that the touch is not optimised out.
        unsafe { std::ptr::write_volatile(block.as_mut_ptr().add(i), 1) };
    }
    std::hint::black_box(&block);
}

/// What `setup` asks for, in words: "SCHED_FIFO priority 50, CPUs [1], memory locked".
pub fn describe(setup: &RealtimeSetup) -> String {
    let mut s = match setup.priority {
        Some(p) => format!("SCHED_FIFO priority {p}"),
        None => "the normal scheduler".to_string(),
    };
    if !setup.cpus.is_empty() {
        s += &format!(", CPUs {:?}", setup.cpus);
    }
    for (n, c) in &setup.node_cpus {
        s += &format!(", `{n}` on CPUs {c:?}");
    }
    if setup.lock_memory {
        s += ", memory locked (stack pre-faulted)";
    }
    s + " (applied to every process of the run)"
}
