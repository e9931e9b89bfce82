//! A user node in a few lines: reads `in.omega1`, publishes `out.y = k·omega1`.
//! Run it with `hil run graphs/user_node.ron` (the graph names it as an `Exec` node);
//! `hil set gain.k 3.0` changes `k` while it runs. Its test steps it through the kind test
//! kit; `tests/user_node_kit.rs` runs it (`cargo test --test user_node_kit`).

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

fn gain(setup: &Setup) -> anyhow::Result<Gain> {
    Ok(Gain {
        k: setup.param("k").unwrap_or(1.0),
        omega: setup.input_signal("in", "omega1")?, // a wrong name fails here, at start-up
        y: setup.output_signal("out", "y")?,
    })
}

fn main() -> std::process::ExitCode {
    run(gain)
}

#[cfg(test)]
mod tests {
    use hil_runtime::{kind::Registry, testing::Kit};

    #[test]
    fn gain_multiplies_and_takes_a_new_k() -> anyhow::Result<()> {
        let registry = Registry::new();
        let mut kit = Kit::with(&registry).exec(
            r#"Exec(program: "gain_node", params: {"k": 2.0}, tunable: {"k": (min: 0.0, max: 10.0)},
                    inputs: {"in": ["omega1"]}, outputs: {"out": ["y"]})"#,
            super::gain, // the same builder `main` runs
        )?;
        kit.input("in", &[1.5]); // rad/s
        assert_eq!(kit.step()?["out"][0], 3.0);
        kit.set("k", 3.0)?; // as `hil set gain.k 3.0`: range checked, from the next cycle
        assert_eq!(kit.step()?.get("out", "y"), 4.5);
        assert!(kit.set("k", 11.0).is_err()); // outside 0 to 10
        Ok(())
    }
}
