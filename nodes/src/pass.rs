//! The `Pass` kind: copies its input `in` to its output `out` — a model that costs
//! nothing, for benchmarks of the runtime and for tests of the wiring.
//!
//! ```ron
//! "model": Pass(),
//! ```

use anyhow::Result;
use hil_runtime::kind::{BuiltIn, Declared, Role};
use hil_runtime::node::{Input, Io, Node, Output, Setup};
use hil_runtime::signals::Ports;
use serde::{Deserialize, Serialize};

hil_runtime::signals! {
    /// The one signal passed on.
    pub struct Token {
        /// Any value.
        x: "",
    }
}

/// A `Pass` node as written in a graph file.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(rename = "Pass", deny_unknown_fields)]
pub struct PassConfig {}

/// The `Pass` kind.
pub struct PassKind;

impl BuiltIn for PassKind {
    const NAME: &'static str = "Pass";
    type Config = PassConfig;
    type Node = Pass;

    fn declare(_: &PassConfig) -> Declared {
        Declared::new(
            Role::Compute,
            Ports::new().input::<Token>("in").output::<Token>("out"),
        )
    }

    fn build(_: PassConfig, setup: &Setup) -> Result<Pass> {
        Ok(Pass {
            input: setup.input("in")?,
            out: setup.output("out")?,
        })
    }
}

/// Copies `in` to `out`.
pub struct Pass {
    input: Input<Token>,
    out: Output<Token>,
}

impl Node for Pass {
    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        let t = io.read(self.input);
        io.write(self.out, &t);
        Ok(())
    }
}
