//! The `Loopback` kind: a driver without hardware or plant, for benchmarks. It samples the
//! cycle number onto `out` at the cycle start and takes `in` back by the deadline, so that a
//! graph driver → model → driver measures the runtime alone.
//!
//! ```ron
//! "driver": Loopback(),
//! ```

use anyhow::Result;
use hil_runtime::kind::{BuiltIn, Declared, Role};
use hil_runtime::node::{Input, Io, Node, Output, Setup};
use hil_runtime::signals::Ports;
use serde::{Deserialize, Serialize};

hil_runtime::signals! {
    /// The one signal a benchmark passes around.
    pub struct Token {
        /// The cycle number the driver sampled.
        x: "",
    }
}

/// A `Loopback` node as written in a graph file.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(rename = "Loopback", deny_unknown_fields)]
pub struct LoopbackConfig {}

/// The `Loopback` kind.
pub struct LoopbackKind;

impl BuiltIn for LoopbackKind {
    const NAME: &'static str = "Loopback";
    type Config = LoopbackConfig;
    type Node = Loopback;

    fn declare(_: &LoopbackConfig) -> Declared {
        Declared::new(
            Role::Driver,
            Ports::new().sampled::<Token>("out").input::<Token>("in"),
        )
    }

    fn build(_: LoopbackConfig, setup: &Setup) -> Result<Loopback> {
        Ok(Loopback {
            out: setup.output("out")?,
            input: setup.input("in")?,
            last: 0.0,
        })
    }
}

/// Samples the cycle number, takes it back.
pub struct Loopback {
    out: Output<Token>,
    input: Input<Token>,
    last: f64,
}

impl Node for Loopback {
    fn sample(&mut self, io: &mut Io) -> Result<()> {
        io.write(
            self.out,
            &Token {
                x: io.cycle() as f64,
            },
        );
        Ok(())
    }

    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        self.last = io.read(self.input).x;
        Ok(())
    }
}
