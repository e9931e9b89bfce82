//! The stimulus node: publishes the actuator signal td = signal(k·T), V.

use anyhow::{Result, anyhow};
use hil_models::signal::Signal;
use hil_runtime::graph::NodeKind;
use hil_runtime::node::{Io, Node, Setup};

/// Publishes `out.u` from a signal of `hil_models::signal`.
pub struct Stimulus {
    signal: Signal,
}

impl Stimulus {
    /// Builds the signal of the node's spec.
    pub fn new(setup: &Setup) -> Result<Stimulus> {
        let NodeKind::Stimulus { signal } = &setup.node.kind else {
            return Err(anyhow!("node `{}` is not a Stimulus", setup.node.name));
        };
        let signal = signal.build(&setup.graph.dir).map_err(|e| anyhow!("{e}"))?;
        Ok(Stimulus { signal })
    }
}

impl Node for Stimulus {
    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        let u = self.signal.value(io.t());
        io.set("out", "u", u);
        Ok(())
    }
}
