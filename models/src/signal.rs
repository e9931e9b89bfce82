//! Stimulus signals: step, ramp, sine, square, chirp (linear and logarithmic), multisine,
//! stepped sine, PRBS, band-limited noise, CSV table, a delayed (windowed) signal, sums. Values are functions of model time `t` (s);
//! random ones are seeded and deterministic ([`crate::random`]),
//! so the same spec gives the same bits whatever the call pattern.

use crate::params::{FieldError, ParamError, Validate, finite, non_negative, positive, resolve};
use crate::random::{Lfsr, hash_uniform};
use crate::table::Table;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// Phase choice of a multisine.
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub enum MultisinePhases {
    /// Schroeder phases φ_k = −π k (k−1) / N (low crest factor).
    #[default]
    Schroeder,
    /// All components in sine phase.
    Zero,
    /// Uniform random phases from a seed.
    Random(u64),
}

fn half() -> f64 {
    0.5
}
fn ten() -> u32 {
    10
}

/// A stimulus specification (RON). Times in s, frequencies in Hz, values in the unit of the
/// port it drives (usually V at an amplifier input).
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub enum SignalSpec {
    /// A constant `value`.
    Constant {
        /// Value.
        value: f64,
    },
    /// `offset` before `time`, `offset + amplitude` from `time` on.
    Step {
        /// Step time, s.
        time: f64,
        /// Step height.
        amplitude: f64,
        /// Value before the step.
        #[serde(default)]
        offset: f64,
    },
    /// `offset + slope·(clamp(t, start, end) − start)`.
    Ramp {
        /// Slope, unit/s.
        slope: f64,
        /// Start time, s.
        #[serde(default)]
        start: f64,
        /// End time, s (the value is held after it); none = never.
        #[serde(default)]
        end: Option<f64>,
        /// Initial value.
        #[serde(default)]
        offset: f64,
    },
    /// `offset + amplitude·sin(2π f t + phase)`.
    Sine {
        /// Amplitude.
        amplitude: f64,
        /// Frequency, Hz.
        freq_hz: f64,
        /// Phase, degrees.
        #[serde(default)]
        phase_deg: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// `offset ± amplitude`: + during the first `duty` fraction of each period.
    Square {
        /// Amplitude.
        amplitude: f64,
        /// Frequency, Hz.
        freq_hz: f64,
        /// Duty cycle in (0, 1), default 0.5.
        #[serde(default = "half")]
        duty: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// Swept sine from `f0` to `f1` over `duration`; linear or logarithmic (exponential) sweep.
    Chirp {
        /// Start frequency, Hz.
        f0: f64,
        /// End frequency, Hz.
        f1: f64,
        /// Sweep duration, s.
        duration: f64,
        /// Amplitude.
        amplitude: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Logarithmic sweep (requires f0, f1 > 0).
        #[serde(default)]
        log: bool,
        /// Repeat the sweep after `duration` (otherwise the value is `offset` afterwards).
        #[serde(default)]
        repeat: bool,
    },
    /// Sum of sines `amplitude·sin(2π f_k t + φ_k)` for each frequency.
    Multisine {
        /// Component frequencies, Hz.
        freqs_hz: Vec<f64>,
        /// Amplitude of each component.
        amplitude: f64,
        /// Phase choice.
        #[serde(default)]
        phases: MultisinePhases,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// Stepped sine: `amplitude·sin(2π f_k (t − t_k))` for `dwell` s at each frequency of
    /// `freqs_hz` in turn (`t_k = k·dwell`, each step starts at phase 0), `offset` after the
    /// last step. For frequency-response measurement one line at a time.
    SteppedSine {
        /// Frequencies, Hz, in the order played.
        freqs_hz: Vec<f64>,
        /// Amplitude.
        amplitude: f64,
        /// Time spent at each frequency, s.
        dwell: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// Maximal-length pseudo-random binary sequence: `offset ± amplitude`, one bit per `bit_time`.
    Prbs {
        /// Seed of the initial register state.
        seed: u64,
        /// Amplitude.
        amplitude: f64,
        /// Bit duration, s.
        bit_time: f64,
        /// Register length 2..=32 (period 2^order − 1 bits), default 10.
        #[serde(default = "ten")]
        order: u32,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// Gaussian noise of standard deviation `std`, a new sample every `hold` s (pure function of t).
    Noise {
        /// Seed.
        seed: u64,
        /// Standard deviation.
        std: f64,
        /// Sample-and-hold time, s.
        hold: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// Piecewise-linear table from a CSV file (columns: t in s, value).
    Table {
        /// CSV path, relative to the referencing file's directory.
        path: PathBuf,
        /// Repeat the table.
        #[serde(default)]
        periodic: bool,
    },
    /// `signal` started late: 0 before `start` (s), `signal(t − start)` from then on, and 0
    /// again after `duration` (s) if given. Schedules an excitation after other phases.
    Delayed {
        /// Start time, s.
        start: f64,
        /// How long the signal plays, s (none = for ever).
        #[serde(default)]
        duration: Option<f64>,
        /// The signal, with its own time starting at 0.
        signal: Box<SignalSpec>,
    },
    /// Sum of signals.
    Sum(Vec<SignalSpec>),
}

#[derive(Clone, Debug)]
enum Kind {
    Constant(f64),
    Step {
        time: f64,
        amplitude: f64,
        offset: f64,
    },
    Ramp {
        slope: f64,
        start: f64,
        end: f64,
        offset: f64,
    },
    Sine {
        amplitude: f64,
        w: f64,
        phase: f64,
        offset: f64,
    },
    Square {
        amplitude: f64,
        f: f64,
        duty: f64,
        offset: f64,
    },
    Chirp {
        f0: f64,
        f1: f64,
        duration: f64,
        amplitude: f64,
        offset: f64,
        log: bool,
        repeat: bool,
    },
    Multisine {
        w: Vec<f64>,
        phase: Vec<f64>,
        amplitude: f64,
        offset: f64,
    },
    SteppedSine {
        w: Vec<f64>,
        amplitude: f64,
        dwell: f64,
        offset: f64,
    },
    Prbs {
        lfsr: Lfsr,
        index: u64,
        bit: bool,
        amplitude: f64,
        bit_time: f64,
        offset: f64,
    },
    Noise {
        seed: u64,
        std: f64,
        hold: f64,
        offset: f64,
    },
    Table(Table),
    Delayed {
        start: f64,
        end: f64,
        signal: Box<Signal>,
    },
    Sum(Vec<Signal>),
}

/// A built, stateful-but-deterministic signal generator.
#[derive(Clone, Debug)]
pub struct Signal {
    kind: Kind,
}

impl Signal {
    /// Value at model time `t`, s.
    pub fn value(&mut self, t: f64) -> f64 {
        match &mut self.kind {
            Kind::Constant(v) => *v,
            Kind::Step {
                time,
                amplitude,
                offset,
            } => {
                if t >= *time {
                    *offset + *amplitude
                } else {
                    *offset
                }
            }
            Kind::Ramp {
                slope,
                start,
                end,
                offset,
            } => *offset + *slope * (t.clamp(*start, *end) - *start),
            Kind::Sine {
                amplitude,
                w,
                phase,
                offset,
            } => *offset + *amplitude * (*w * t + *phase).sin(),
            Kind::Square {
                amplitude,
                f,
                duty,
                offset,
            } => {
                let frac = (t * *f).rem_euclid(1.0);
                if frac < *duty {
                    *offset + *amplitude
                } else {
                    *offset - *amplitude
                }
            }
            Kind::Chirp {
                f0,
                f1,
                duration,
                amplitude,
                offset,
                log,
                repeat,
            } => {
                let mut tau = t;
                if *repeat {
                    tau = t.rem_euclid(*duration);
                } else if t > *duration || t < 0.0 {
                    return *offset;
                }
                *offset + *amplitude * chirp_phase(*f0, *f1, *duration, *log, tau).sin()
            }
            Kind::Multisine {
                w,
                phase,
                amplitude,
                offset,
            } => {
                *offset
                    + *amplitude
                        * w.iter()
                            .zip(phase.iter())
                            .map(|(w, p)| (w * t + p).sin())
                            .sum::<f64>()
            }
            Kind::SteppedSine {
                w,
                amplitude,
                dwell,
                offset,
            } => {
                if t < 0.0 {
                    return *offset;
                }
                let k = (t / *dwell).floor() as usize;
                match w.get(k) {
                    Some(wk) => *offset + *amplitude * (wk * (t - k as f64 * *dwell)).sin(),
                    None => *offset,
                }
            }
            Kind::Prbs {
                lfsr,
                index,
                bit,
                amplitude,
                bit_time,
                offset,
            } => {
                let k = if t <= 0.0 {
                    0
                } else {
                    (t / *bit_time).floor() as u64
                } + 1;
                if k < *index {
                    lfsr.reset();
                    *index = 0;
                }
                while *index < k {
                    *bit = lfsr.next_bit();
                    *index += 1;
                }
                if *bit {
                    *offset + *amplitude
                } else {
                    *offset - *amplitude
                }
            }
            Kind::Noise {
                seed,
                std,
                hold,
                offset,
            } => {
                let k = (t / *hold).floor() as i64 as u64;
                let u1 = hash_uniform(*seed, 2 * k);
                let u2 = hash_uniform(*seed, 2 * k + 1);
                *offset + *std * (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
            }
            Kind::Table(tab) => tab.value(t),
            Kind::Delayed { start, end, signal } => {
                if t < *start || t >= *end {
                    0.0
                } else {
                    signal.value(t - *start)
                }
            }
            Kind::Sum(v) => v.iter_mut().map(|s| s.value(t)).sum(),
        }
    }
}

/// Phase (rad) of a chirp at time `tau` in [0, duration].
pub fn chirp_phase(f0: f64, f1: f64, duration: f64, log: bool, tau: f64) -> f64 {
    if log && (f1 - f0).abs() > 0.0 {
        let k = (f1 / f0).ln();
        2.0 * PI * f0 * duration / k * ((k * tau / duration).exp() - 1.0)
    } else {
        2.0 * PI * (f0 * tau + (f1 - f0) * tau * tau / (2.0 * duration))
    }
}

impl SignalSpec {
    /// Builds the generator; `base_dir` resolves relative CSV paths.
    pub fn build(&self, base_dir: &Path) -> Result<Signal, ParamError> {
        let kind = match self {
            SignalSpec::Constant { value } => Kind::Constant(*value),
            SignalSpec::Step {
                time,
                amplitude,
                offset,
            } => Kind::Step {
                time: *time,
                amplitude: *amplitude,
                offset: *offset,
            },
            SignalSpec::Ramp {
                slope,
                start,
                end,
                offset,
            } => Kind::Ramp {
                slope: *slope,
                start: *start,
                end: end.unwrap_or(f64::INFINITY),
                offset: *offset,
            },
            SignalSpec::Sine {
                amplitude,
                freq_hz,
                phase_deg,
                offset,
            } => Kind::Sine {
                amplitude: *amplitude,
                w: 2.0 * PI * freq_hz,
                phase: phase_deg.to_radians(),
                offset: *offset,
            },
            SignalSpec::Square {
                amplitude,
                freq_hz,
                duty,
                offset,
            } => Kind::Square {
                amplitude: *amplitude,
                f: *freq_hz,
                duty: *duty,
                offset: *offset,
            },
            SignalSpec::Chirp {
                f0,
                f1,
                duration,
                amplitude,
                offset,
                log,
                repeat,
            } => Kind::Chirp {
                f0: *f0,
                f1: *f1,
                duration: *duration,
                amplitude: *amplitude,
                offset: *offset,
                log: *log,
                repeat: *repeat,
            },
            SignalSpec::Multisine {
                freqs_hz,
                amplitude,
                phases,
                offset,
            } => {
                let n = freqs_hz.len();
                let phase = (0..n)
                    .map(|k| match phases {
                        MultisinePhases::Schroeder => -PI * ((k + 1) * k) as f64 / n as f64,
                        MultisinePhases::Zero => 0.0,
                        MultisinePhases::Random(seed) => 2.0 * PI * hash_uniform(*seed, k as u64),
                    })
                    .collect();
                Kind::Multisine {
                    w: freqs_hz.iter().map(|f| 2.0 * PI * f).collect(),
                    phase,
                    amplitude: *amplitude,
                    offset: *offset,
                }
            }
            SignalSpec::SteppedSine {
                freqs_hz,
                amplitude,
                dwell,
                offset,
            } => Kind::SteppedSine {
                w: freqs_hz.iter().map(|f| 2.0 * PI * f).collect(),
                amplitude: *amplitude,
                dwell: *dwell,
                offset: *offset,
            },
            SignalSpec::Prbs {
                seed,
                amplitude,
                bit_time,
                order,
                offset,
            } => Kind::Prbs {
                lfsr: Lfsr::new(*order, *seed),
                index: 0,
                bit: false,
                amplitude: *amplitude,
                bit_time: *bit_time,
                offset: *offset,
            },
            SignalSpec::Noise {
                seed,
                std,
                hold,
                offset,
            } => Kind::Noise {
                seed: *seed,
                std: *std,
                hold: *hold,
                offset: *offset,
            },
            SignalSpec::Table { path, periodic } => {
                Kind::Table(Table::from_csv(&resolve(base_dir, path), 1, *periodic)?)
            }
            SignalSpec::Delayed {
                start,
                duration,
                signal,
            } => Kind::Delayed {
                start: *start,
                end: duration.map_or(f64::INFINITY, |d| start + d),
                signal: Box::new(signal.build(base_dir)?),
            },
            SignalSpec::Sum(v) => Kind::Sum(
                v.iter()
                    .map(|s| s.build(base_dir))
                    .collect::<Result<_, _>>()?,
            ),
        };
        Ok(Signal { kind })
    }
}

/// Checks a list of frequencies (Hz): not empty, each finite and positive (or ≥ 0 with
/// `zero_ok`); errors name `field[k]`.
pub fn frequencies(field: &str, freqs: &[f64], zero_ok: bool) -> Result<(), FieldError> {
    if freqs.is_empty() {
        return Err(FieldError::new(
            field,
            "must list at least one frequency in Hz, got an empty list",
        ));
    }
    for (k, f) in freqs.iter().enumerate() {
        let name = format!("{field}[{k}]");
        if zero_ok {
            non_negative(&name, *f, "frequency in Hz")?;
        } else {
            positive(&name, *f, "frequency in Hz")?;
        }
    }
    Ok(())
}

impl Validate for SignalSpec {
    fn validate(&self) -> Result<(), FieldError> {
        match self {
            SignalSpec::Constant { value } => finite("value", *value, "value"),
            SignalSpec::Step {
                time,
                amplitude,
                offset,
            } => {
                finite("time", *time, "time in s")?;
                finite("amplitude", *amplitude, "amplitude")?;
                finite("offset", *offset, "offset")
            }
            SignalSpec::Ramp {
                slope,
                start,
                end,
                offset,
            } => {
                finite("slope", *slope, "slope per s")?;
                finite("start", *start, "time in s")?;
                if let Some(e) = end {
                    finite("end", *e, "time in s")?;
                    if *e < *start {
                        return Err(FieldError::new(
                            "end",
                            format!("must not be before `start` ({start} s), got {e}"),
                        ));
                    }
                }
                finite("offset", *offset, "offset")
            }
            SignalSpec::Sine {
                amplitude,
                freq_hz,
                phase_deg,
                offset,
            } => {
                finite("amplitude", *amplitude, "amplitude")?;
                non_negative("freq_hz", *freq_hz, "frequency in Hz")?;
                finite("phase_deg", *phase_deg, "phase in degrees")?;
                finite("offset", *offset, "offset")
            }
            SignalSpec::Square {
                amplitude,
                freq_hz,
                duty,
                offset,
            } => {
                finite("amplitude", *amplitude, "amplitude")?;
                positive("freq_hz", *freq_hz, "frequency in Hz")?;
                if !(duty.is_finite() && *duty > 0.0 && *duty < 1.0) {
                    return Err(FieldError::new(
                        "duty",
                        format!("must be a duty fraction strictly between 0 and 1, got {duty}"),
                    ));
                }
                finite("offset", *offset, "offset")
            }
            SignalSpec::Chirp {
                f0,
                f1,
                duration,
                amplitude,
                offset,
                log,
                ..
            } => {
                if *log {
                    positive("f0", *f0, "start frequency in Hz (logarithmic sweep)")?;
                    positive("f1", *f1, "end frequency in Hz (logarithmic sweep)")?;
                } else {
                    non_negative("f0", *f0, "start frequency in Hz")?;
                    non_negative("f1", *f1, "end frequency in Hz")?;
                }
                positive("duration", *duration, "duration in s")?;
                finite("amplitude", *amplitude, "amplitude")?;
                finite("offset", *offset, "offset")
            }
            SignalSpec::Multisine {
                freqs_hz,
                amplitude,
                offset,
                ..
            } => {
                frequencies("freqs_hz", freqs_hz, true)?;
                finite("amplitude", *amplitude, "amplitude")?;
                finite("offset", *offset, "offset")
            }
            SignalSpec::SteppedSine {
                freqs_hz,
                amplitude,
                dwell,
                offset,
            } => {
                frequencies("freqs_hz", freqs_hz, false)?;
                finite("amplitude", *amplitude, "amplitude")?;
                positive("dwell", *dwell, "time per frequency in s")?;
                finite("offset", *offset, "offset")
            }
            SignalSpec::Prbs {
                amplitude,
                bit_time,
                order,
                offset,
                ..
            } => {
                finite("amplitude", *amplitude, "amplitude")?;
                positive("bit_time", *bit_time, "bit time in s")?;
                if !(2..=32).contains(order) {
                    return Err(FieldError::new(
                        "order",
                        format!("must be a register length from 2 to 32, got {order}"),
                    ));
                }
                finite("offset", *offset, "offset")
            }
            SignalSpec::Noise {
                std, hold, offset, ..
            } => {
                non_negative("std", *std, "standard deviation")?;
                positive("hold", *hold, "hold time in s")?;
                finite("offset", *offset, "offset")
            }
            SignalSpec::Table { .. } => Ok(()),
            SignalSpec::Delayed {
                start,
                duration,
                signal,
            } => {
                finite("start", *start, "start time in s")?;
                if let Some(d) = duration {
                    positive("duration", *d, "duration in s")?;
                }
                signal.validate().map_err(|e| e.within("signal"))
            }
            SignalSpec::Sum(v) => {
                for (k, s) in v.iter().enumerate() {
                    s.validate().map_err(|e| e.within(&format!("[{k}]")))?;
                }
                Ok(())
            }
        }
    }
}
