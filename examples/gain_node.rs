//! A user node in a few lines: reads `in.omega1`, publishes `out.y = k·omega1`.
//! Run it with `hil run graphs/user_node.ron` (the graph names it as an `Exec` node);
//! `hil set gain.k 3.0` changes `k` while it runs.

use hil_runtime::node::{InSignal, Io, Node, OutSignal, Setup};
use hil_runtime::node_loop::run;

struct Gain {
    k: f64,
    omega: InSignal,
    y: OutSignal,
}

impl Node for Gain {
    fn cycle(&mut self, io: &mut Io) -> anyhow::Result<()> {
        io.set(self.y, self.k * io.get(self.omega));
        Ok(())
    }

    // `hil set gain.k 3.0` (the graph declares `k` tunable, with its range).
    fn set_param(&mut self, _name: &str, value: f64) -> anyhow::Result<()> {
        self.k = value;
        Ok(())
    }
}

fn main() -> std::process::ExitCode {
    run(|setup: &Setup| {
        Ok(Gain {
            k: setup.param("k").unwrap_or(1.0),
            omega: setup.input_signal("in", "omega1")?,
            y: setup.output_signal("out", "y")?,
        })
    })
}
