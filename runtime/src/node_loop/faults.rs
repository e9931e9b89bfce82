//! Faults a graph injects into a node (`faults:`): a panic, an error, an exit or a stall,
//! each in a chosen cycle of a chosen generation.

use crate::graph::{FaultKind, Graph};
use crate::node::NodeEnv;
use anyhow::{Result, anyhow};

/// Strikes the faults the graph injects into this node in `cycle`.
///
/// A fault strikes once, in the first cycle at or after the one it names that this process
/// runs (a late process may skip cycles to catch up; the fault is not lost with them).
/// `struck` holds a bit per fault of the graph.
pub(crate) fn inject(graph: &Graph, env: &NodeEnv, cycle: u64, struck: &mut u64) -> Result<()> {
    for (n, f) in graph.spec.faults.iter().enumerate().take(64) {
        if f.node != env.name
            || cycle < f.cycle
            || f.generation != env.generation
            || *struck & (1 << n) != 0
        {
            continue;
        }
        *struck |= 1 << n;
        match f.fault {
            FaultKind::Panic => panic!("injected fault in cycle {cycle}"),
            FaultKind::Error => return Err(anyhow!("injected fault in cycle {cycle}")),
            FaultKind::Exit => std::process::exit(3),
            FaultKind::Sleep(s) => std::thread::sleep(std::time::Duration::from_secs_f64(s)),
        }
    }
    Ok(())
}
