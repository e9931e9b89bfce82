//! A user node in a few lines: reads `in.omega1`, publishes `out.y = k·omega1`.
//! Run it with `hil run graphs/user_node.ron` (the graph names it as an `Exec` node).

use hil_runtime::node::{Io, Node, Setup, run};

struct Gain {
    k: f64,
}

impl Node for Gain {
    fn cycle(&mut self, io: &mut Io) -> anyhow::Result<()> {
        let omega = io.get("in", "omega1");
        io.set("out", "y", self.k * omega);
        Ok(())
    }
}

fn main() -> std::process::ExitCode {
    run(|setup: &Setup| {
        Ok(Gain {
            k: setup.param("k").unwrap_or(1.0),
        })
    })
}
