//! The excitation schedule of an identification run (what `hil identify` fits):
//!
//! 1. constant-speed plateaus in both directions under the [speed loop](crate::speed_loop)
//!    (`+s₁, −s₁, +s₂, −s₂, …`): the steady currents give viscous and Coulomb friction,
//!    `Kt·i = B·ω + T_c·sgn ω`;
//! 2. the loop settles at `excitation_speed`, a speed high enough that the shaft does not
//!    reverse (Coulomb friction then stays a constant and the plant is linear);
//! 3. an excitation current is superposed on the loop's output: a Schroeder multisine, a
//!    chirp or a stepped sine. Above the loop's crossover the shaft responds as in open
//!    loop; the frequency response and the inertia come from this part.
//!
//! The plan gives the speed loop's profile ([`IdentificationPlan::speed_loop`]) and the
//! stimulus that plays the excitation at the right time ([`IdentificationPlan::stimulus`],
//! a [`SignalSpec::Delayed`]), so that a graph runs it with the ordinary stimulus node and a
//! speed-loop node. [`IdentificationPlan::check`] keeps the amplitudes inside the rig's
//! current limit and the speeds inside what the supply can reach.

use crate::estimate::EstimatorSpec;
use crate::params::{FieldError, Validate, finite, positive};
use crate::signal::{MultisinePhases, SignalSpec};
use crate::speed_loop::{SpeedLoopPlant, SpeedLoopSpec, SpeedStep};
use serde::{Deserialize, Serialize};

/// The excitation played after the plateaus (current, A, added to the speed loop's output).
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub enum Excitation {
    /// Schroeder multisine of `lines` lines spaced logarithmically from `f_lo` to `f_hi`
    /// (Hz), each rounded to a multiple of `1/period` so that the signal repeats every
    /// `period` s; `amplitude` A per line.
    Multisine {
        /// Lowest line, Hz.
        f_lo: f64,
        /// Highest line, Hz.
        f_hi: f64,
        /// Number of lines before rounding (duplicates after rounding are dropped).
        lines: u32,
        /// Amplitude of each line, A.
        amplitude: f64,
        /// Period, s (the frequency grid is 1/period).
        period: f64,
    },
    /// Sine sweep from `f0` to `f1` (Hz) over the excitation time, `amplitude` A.
    Chirp {
        /// Start frequency, Hz.
        f0: f64,
        /// End frequency, Hz.
        f1: f64,
        /// Amplitude, A.
        amplitude: f64,
        /// Logarithmic sweep.
        log: bool,
    },
    /// One sine at a time, `dwell` s at each of `freqs_hz`, `amplitude` A.
    SteppedSine {
        /// Frequencies, Hz.
        freqs_hz: Vec<f64>,
        /// Amplitude, A.
        amplitude: f64,
        /// Time per frequency, s.
        dwell: f64,
    },
}

impl Excitation {
    /// The signal (its own time from 0) and how long it plays, s; `time` is the
    /// excitation time of the plan (the stepped sine plays `freqs × dwell` instead).
    pub fn signal(&self, time: f64) -> (SignalSpec, f64) {
        match self {
            Excitation::Multisine {
                amplitude, period, ..
            } => (
                SignalSpec::Multisine {
                    freqs_hz: self.lines_hz(),
                    amplitude: *amplitude,
                    phases: MultisinePhases::Schroeder,
                    offset: 0.0,
                },
                (time / period).round().max(1.0) * period,
            ),
            Excitation::Chirp {
                f0,
                f1,
                amplitude,
                log,
            } => (
                SignalSpec::Chirp {
                    f0: *f0,
                    f1: *f1,
                    duration: time,
                    amplitude: *amplitude,
                    offset: 0.0,
                    log: *log,
                    repeat: false,
                },
                time,
            ),
            Excitation::SteppedSine {
                freqs_hz,
                amplitude,
                dwell,
            } => (
                SignalSpec::SteppedSine {
                    freqs_hz: freqs_hz.clone(),
                    amplitude: *amplitude,
                    dwell: *dwell,
                    offset: 0.0,
                },
                dwell * freqs_hz.len() as f64,
            ),
        }
    }

    /// The excited frequencies, Hz: the multisine's lines after rounding, the stepped
    /// sine's frequencies, nothing for a chirp (it covers a band).
    pub fn lines_hz(&self) -> Vec<f64> {
        match self {
            Excitation::Multisine {
                f_lo,
                f_hi,
                lines,
                period,
                ..
            } => {
                let n = (*lines).max(1);
                let df = 1.0 / period;
                let mut out: Vec<f64> = (0..n)
                    .map(|k| {
                        let x = if n == 1 {
                            0.0
                        } else {
                            k as f64 / (n - 1) as f64
                        };
                        let f = f_lo * (f_hi / f_lo).powf(x);
                        ((f / df).round().max(1.0)) * df
                    })
                    .collect();
                out.dedup_by(|a, b| (*a - *b).abs() < 0.5 * df);
                out
            }
            Excitation::Chirp { .. } => Vec::new(),
            Excitation::SteppedSine { freqs_hz, .. } => freqs_hz.clone(),
        }
    }
}

impl Validate for Excitation {
    fn validate(&self) -> Result<(), FieldError> {
        match self {
            Excitation::Multisine {
                f_lo,
                f_hi,
                lines,
                amplitude,
                period,
            } => {
                positive("f_lo", *f_lo, "lowest line in Hz")?;
                positive("f_hi", *f_hi, "highest line in Hz")?;
                if f_hi < f_lo {
                    return Err(FieldError::new(
                        "f_hi",
                        format!("must not be below `f_lo` ({f_lo} Hz), got {f_hi}"),
                    ));
                }
                if *lines == 0 {
                    return Err(FieldError::new("lines", "must be at least 1, got 0"));
                }
                positive("amplitude", *amplitude, "current per line in A")?;
                positive("period", *period, "period in s")
            }
            Excitation::Chirp {
                f0, f1, amplitude, ..
            } => {
                positive("f0", *f0, "start frequency in Hz")?;
                positive("f1", *f1, "end frequency in Hz")?;
                positive("amplitude", *amplitude, "current in A")
            }
            Excitation::SteppedSine { amplitude, .. } => {
                positive("amplitude", *amplitude, "current in A")?;
                self.signal(1.0).0.validate()
            }
        }
    }
}

/// An identification run: plateaus, then an excitation at a constant mean speed.
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IdentificationPlan {
    /// Plateau speeds, rad/s (> 0); each is played forwards then backwards.
    pub speeds: Vec<f64>,
    /// Time held at each plateau, s.
    pub hold: f64,
    /// Ramp acceleration between set points, rad/s².
    pub accel: f64,
    /// Mean speed during the excitation, rad/s.
    pub excitation_speed: f64,
    /// Time at the excitation speed before the excitation starts, s.
    pub settle: f64,
    /// The excitation.
    pub excitation: Excitation,
    /// How long the multisine or chirp plays, s (a multisine is rounded to whole periods).
    pub excitation_time: f64,
    /// Speed-loop crossover, Hz.
    pub bandwidth_hz: f64,
    /// Speed estimator of the loop.
    pub estimator: EstimatorSpec,
}

impl IdentificationPlan {
    /// The default run: plateaus at ±40, ±80, ±160, ±320 rad/s for 1.5 s each, then 12 s
    /// of a 2–200 Hz multisine (20 lines, 0.05 A each, 1 s period) at 120 rad/s, under a
    /// 5 Hz speed loop (about 27 s in all).
    pub fn standard() -> IdentificationPlan {
        IdentificationPlan {
            speeds: vec![40.0, 80.0, 160.0, 320.0],
            hold: 1.5,
            accel: 2000.0,
            excitation_speed: 120.0,
            settle: 0.5,
            excitation: Excitation::Multisine {
                f_lo: 2.0,
                f_hi: 200.0,
                lines: 20,
                amplitude: 0.05,
                period: 1.0,
            },
            excitation_time: 12.0,
            bandwidth_hz: 5.0,
            estimator: EstimatorSpec::FilteredDifference { cutoff_hz: 50.0 },
        }
    }

    /// The speed loop that plays the plateaus and then holds the excitation speed.
    pub fn speed_loop(&self) -> SpeedLoopSpec {
        let mut profile = Vec::with_capacity(2 * self.speeds.len() + 1);
        for &s in &self.speeds {
            for sign in [1.0, -1.0] {
                profile.push(SpeedStep {
                    speed: sign * s,
                    hold: self.hold,
                });
            }
        }
        profile.push(SpeedStep {
            speed: self.excitation_speed,
            hold: self.settle + self.excitation_duration(),
        });
        SpeedLoopSpec {
            bandwidth_hz: self.bandwidth_hz,
            estimator: self.estimator,
            accel: self.accel,
            profile,
        }
    }

    /// How long the excitation plays, s.
    pub fn excitation_duration(&self) -> f64 {
        self.excitation.signal(self.excitation_time).1
    }

    /// Time the excitation starts, s (after the plateaus, the ramp and the settling time).
    pub fn excitation_start(&self) -> f64 {
        let spec = self.speed_loop();
        let p = crate::speed_loop::SpeedProfile::new(&spec.profile, spec.accel);
        let last = spec.profile.len() - 1;
        p.hold_interval(last).map_or(0.0, |(from, _)| from) + self.settle
    }

    /// Whole run, s.
    pub fn duration(&self) -> f64 {
        self.excitation_start() + self.excitation_duration()
    }

    /// The stimulus for the run: the excitation current (A) from [`Self::excitation_start`]
    /// for [`Self::excitation_duration`], 0 before and after.
    pub fn stimulus(&self) -> SignalSpec {
        let (signal, duration) = self.excitation.signal(self.excitation_time);
        SignalSpec::Delayed {
            start: self.excitation_start(),
            duration: Some(duration),
            signal: Box::new(signal),
        }
    }

    /// Largest |excitation current| over the run, A (sampled at a tenth of `dt`).
    pub fn peak_current(&self, dt: f64) -> f64 {
        let (spec, duration) = self.excitation.signal(self.excitation_time);
        let Ok(mut s) = spec.build(std::path::Path::new(".")) else {
            return f64::INFINITY;
        };
        let h = dt / 10.0;
        let n = (duration / h).ceil() as usize;
        (0..n)
            .map(|k| s.value(k as f64 * h).abs())
            .fold(0.0, f64::max)
    }

    /// Checks the plan against a rig: the excitation's peak current and the ramps' current
    /// `J·accel/Kt` each within half the current limit (the other half is left to the loop
    /// and friction), every speed below `max_speed` (rad/s, e.g. 80 % of supply/Ke).
    pub fn check(&self, plant: &SpeedLoopPlant, max_speed: f64) -> Result<(), FieldError> {
        self.validate()?;
        let half = 0.5 * plant.i_limit;
        let peak = self.peak_current(plant.dt);
        if peak > half {
            return Err(FieldError::new(
                "excitation",
                format!(
                    "peaks at {peak:.3} A, more than half the current limit ({half:.3} A); lower its amplitude"
                ),
            ));
        }
        let ramp = plant.j * self.accel / plant.kt;
        if ramp > half {
            return Err(FieldError::new(
                "accel",
                format!(
                    "needs {ramp:.3} A on the ramps (J·accel/Kt), more than half the current limit ({half:.3} A); lower it"
                ),
            ));
        }
        let fastest = self
            .speeds
            .iter()
            .copied()
            .fold(self.excitation_speed.abs(), f64::max);
        if fastest > max_speed {
            return Err(FieldError::new(
                "speeds",
                format!(
                    "reach {fastest} rad/s, above the {max_speed:.1} rad/s the supply allows; lower them"
                ),
            ));
        }
        Ok(())
    }
}

impl Validate for IdentificationPlan {
    fn validate(&self) -> Result<(), FieldError> {
        if self.speeds.is_empty() {
            return Err(FieldError::new(
                "speeds",
                "must list at least one plateau speed in rad/s",
            ));
        }
        for (k, s) in self.speeds.iter().enumerate() {
            positive(&format!("speeds[{k}]"), *s, "plateau speed in rad/s")?;
        }
        positive("hold", self.hold, "plateau time in s")?;
        positive("accel", self.accel, "ramp acceleration in rad/s²")?;
        finite("excitation_speed", self.excitation_speed, "speed in rad/s")?;
        if !(self.settle.is_finite() && self.settle >= 0.0) {
            return Err(FieldError::new(
                "settle",
                format!("must be a non-negative time in s, got {}", self.settle),
            ));
        }
        self.excitation
            .validate()
            .map_err(|e| e.within("excitation"))?;
        positive("excitation_time", self.excitation_time, "time in s")?;
        self.speed_loop().validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn standard_plan_timing_and_lines() {
        let p = IdentificationPlan::standard();
        p.validate().unwrap();
        let lines = p.excitation.lines_hz();
        assert_eq!(lines.first(), Some(&2.0));
        assert_eq!(lines.last(), Some(&200.0));
        assert!(lines.windows(2).all(|w| w[1] > w[0]));
        assert!(lines.iter().all(|f| (f - f.round()).abs() < 1e-9));
        // Ramps 0 → 40 → −40 → 80 → … → −320 → 120 rad/s at 2000 rad/s².
        let ramps = [40.0, 80.0, 120.0, 160.0, 240.0, 320.0, 480.0, 640.0, 440.0];
        let expect = 8.0 * p.hold + ramps.iter().sum::<f64>() / p.accel + p.settle;
        assert!((p.excitation_start() - expect).abs() < 1e-9);
        assert!((p.duration() - expect - 12.0).abs() < 1e-9);
        // The stimulus is zero before the start and plays the multisine after.
        let mut s = p.stimulus().build(std::path::Path::new(".")).unwrap();
        assert_eq!(s.value(expect - 1e-6), 0.0);
        let h = 1e-4;
        let v: Vec<f64> = (0..10_000)
            .map(|k| s.value(expect + k as f64 * h))
            .collect();
        // Line at 2 Hz over one whole period: amplitude 0.05 A.
        let (mut c, mut q) = (0.0, 0.0);
        for (k, x) in v.iter().enumerate() {
            let ph = 2.0 * PI * 2.0 * k as f64 * h;
            c += x * ph.cos();
            q += x * ph.sin();
        }
        let amp = 2.0 * (c * c + q * q).sqrt() / v.len() as f64;
        assert!((amp - 0.05).abs() < 1e-6, "{amp}");
    }

    #[test]
    fn limits_are_checked() {
        let plant = SpeedLoopPlant {
            j: 8e-6,
            kt: 0.0373,
            i_limit: 5.0,
            q: 2.0 * PI / 2000.0,
            dt: 1e-3,
        };
        let mut p = IdentificationPlan::standard();
        p.check(&plant, 500.0).unwrap();
        // Peak of a Schroeder multisine is a few times the line amplitude, far below 2.5 A.
        let peak = p.peak_current(1e-3);
        assert!(peak > 0.05 && peak < 0.05 * 20.0, "{peak}");
        assert!(
            p.check(&plant, 150.0)
                .unwrap_err()
                .to_string()
                .contains("speeds")
        );
        p.excitation = Excitation::Chirp {
            f0: 1.0,
            f1: 100.0,
            amplitude: 3.0,
            log: true,
        };
        assert!(
            p.check(&plant, 500.0)
                .unwrap_err()
                .to_string()
                .contains("excitation")
        );
        p.excitation = Excitation::SteppedSine {
            freqs_hz: vec![5.0, 10.0],
            amplitude: 0.1,
            dwell: 2.0,
        };
        assert!((p.excitation_duration() - 4.0).abs() < 1e-12);
        p.accel = 1e6;
        assert!(
            p.check(&plant, 500.0)
                .unwrap_err()
                .to_string()
                .contains("accel")
        );
    }
}
