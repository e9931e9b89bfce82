//! A pass-through node that is late on purpose: it copies `in.u` to `out.u` and, on the
//! cycles given with `--late 100,250` (or on every cycle with `--late all`), sleeps
//! `--sleep-us` microseconds before publishing.
//! The deadline tests put it between the stimulus and the rig; with `--fail-at N` it
//! fails in cycle N (the tests of runtime failures).

use hil_runtime::node::{InSignal, Io, Node, OutSignal};
use hil_runtime::node_loop::run;

struct Late {
    /// Cycles to be late on; `None`: every cycle.
    cycles: Option<Vec<u64>>,
    sleep: std::time::Duration,
    fail_at: Option<u64>,
    input: InSignal,
    output: OutSignal,
}

impl Node for Late {
    fn cycle(&mut self, io: &mut Io) -> anyhow::Result<()> {
        if self.fail_at == Some(io.cycle()) {
            anyhow::bail!("failing on purpose in cycle {}", io.cycle());
        }
        if self.cycles.as_ref().is_none_or(|c| c.contains(&io.cycle())) {
            std::thread::sleep(self.sleep);
        }
        io.set(self.output, io.get(self.input));
        Ok(())
    }
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
    };
    let cycles = match arg("--late").map(String::as_str) {
        Some("all") => None,
        Some(s) => Some(s.split(',').filter_map(|c| c.trim().parse().ok()).collect()),
        None => Some(Vec::new()),
    };
    let sleep_us: u64 = arg("--sleep-us")
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000);
    let fail_at = arg("--fail-at").and_then(|s| s.parse().ok());
    run(move |setup| {
        Ok(Late {
            cycles: cycles.clone(),
            sleep: std::time::Duration::from_micros(sleep_us),
            fail_at,
            input: setup.input_signal("in", "u")?,
            output: setup.output_signal("out", "u")?,
        })
    })
}
