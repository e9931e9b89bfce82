//! The `Stimulus` kind: publishes the actuator signal td = signal(k·T), V.
//!
//! ```ron
//! "drive": Stimulus(signal: Chirp(f0: 0.5, f1: 20.0, duration: 10.0, amplitude: 1.0)),
//! ```

use anyhow::{Result, anyhow};
use hil_config::{ParamError, Validate};
use hil_models::signal::{Signal, SignalSpec};
use hil_runtime::kind::{BuiltIn, CheckContext, Declared, Role, Tunable};
use hil_runtime::node::{Io, Node, Output, Setup};
use hil_runtime::signals::Ports;
use serde::{Deserialize, Serialize};

hil_runtime::signals! {
    /// Output `out`: the signal.
    pub struct Out {
        /// Signal value, V at the actuator amplifier input.
        u: "V",
    }
}

/// A `Stimulus` node as written in a graph file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(rename = "Stimulus", deny_unknown_fields)]
pub struct StimulusConfig {
    /// The signal (V at the actuator amplifier input).
    pub signal: SignalSpec,
    /// Gain applied to the signal (default 1); `hil set NODE.gain` changes it while it runs.
    #[serde(default = "one")]
    pub gain: f64,
}

fn one() -> f64 {
    1.0
}

/// Largest |gain| `hil set` accepts.
const MAX_GAIN: f64 = 100.0;

/// The `Stimulus` kind.
pub struct StimulusKind;

impl BuiltIn for StimulusKind {
    const NAME: &'static str = "Stimulus";
    type Config = StimulusConfig;
    type Node = Stimulus;

    fn declare(_: &StimulusConfig) -> Declared {
        Declared::new(Role::Compute, Ports::new().output::<Out>("out"))
    }

    fn tunables(c: &StimulusConfig, _dir: &std::path::Path) -> Vec<Tunable> {
        vec![Tunable::new("gain", c.gain, -MAX_GAIN, MAX_GAIN, "")]
    }

    fn check(c: &StimulusConfig, ctx: &mut CheckContext) -> Result<(), ParamError> {
        if !(c.gain.is_finite() && c.gain.abs() <= MAX_GAIN) {
            return Err(ctx.at_key(
                "gain",
                format!(
                    "`gain` must be a number between -{MAX_GAIN} and {MAX_GAIN}, got {}",
                    c.gain
                ),
            ));
        }
        c.signal
            .validate()
            .map_err(|e| ctx.at_key("signal", format!("signal of node `{}`: {e}", ctx.name)))?;
        c.signal.build(ctx.dir)?;
        Ok(())
    }

    fn build(c: StimulusConfig, setup: &Setup) -> Result<Stimulus> {
        Ok(Stimulus {
            signal: c.signal.build(&setup.graph.dir)?,
            gain: c.gain,
            out: setup.output("out")?,
        })
    }
}

/// Publishes `out.u` from a signal of `hil_models::signal`.
pub struct Stimulus {
    signal: Signal,
    gain: f64,
    out: Output<Out>,
}

impl Node for Stimulus {
    fn set_param(&mut self, name: &str, value: f64) -> Result<()> {
        match name {
            "gain" => {
                self.gain = value;
                Ok(())
            }
            _ => Err(anyhow!("a stimulus has no parameter `{name}`")),
        }
    }

    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        let u = self.gain * self.signal.value(io.t());
        io.write(self.out, &Out { u });
        Ok(())
    }
}
