//! Speed loop for identification runs: a PI controller on the encoder speed that follows a
//! profile of constant-speed set points (ramped at a fixed acceleration), with the current
//! clamped to the amplifier's limit and conditional-integration anti-windup. An extra
//! current (an excitation from a stimulus) is added to its output before the clamp.
//!
//! Gains, for an assumed inertia `J` and torque constant `Kt`: `kp = 2π f_c J / Kt`
//! (A per rad/s, crossover `f_c` on the rigid inertia), `ki = kp · 2π f_c / 4` (integral zero
//! at a quarter of the crossover), plus the acceleration feed-forward `J α_ref / Kt` on the
//! ramps. The integrator holds whenever the unclamped command is beyond the limit in the
//! direction of the speed error, so that it does not wind up.
//!
//! Pure arithmetic (no IPC): a node wraps it by calling [`SpeedLoop::step`] once per cycle
//! with the encoder angle and the stimulus current, and sends the returned current to the
//! actuator amplifier (divided by the amplifier's gain in A/V).

use crate::estimate::{Estimator, EstimatorSpec, Measurement, ObserverPlant};
use crate::params::{FieldError, Validate, finite, positive};
use crate::rig::RigParams;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// One set point of a speed profile: ramp to `speed` at the profile's acceleration, then
/// hold it for `hold` s.
#[derive(Deserialize, Serialize, Clone, Copy, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SpeedStep {
    /// Speed, rad/s.
    pub speed: f64,
    /// Time held at that speed after the ramp, s.
    pub hold: f64,
}

fn default_bandwidth() -> f64 {
    5.0
}
fn default_accel() -> f64 {
    2000.0
}
fn default_estimator() -> EstimatorSpec {
    EstimatorSpec::FilteredDifference { cutoff_hz: 50.0 }
}

/// Settings of a speed loop (RON, e.g. in a graph file).
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SpeedLoopSpec {
    /// Crossover frequency of the loop on the assumed inertia, Hz (default 5).
    #[serde(default = "default_bandwidth")]
    pub bandwidth_hz: f64,
    /// Speed estimator on the encoder angle (default `FilteredDifference(cutoff_hz: 50.0)`).
    #[serde(default = "default_estimator")]
    pub estimator: EstimatorSpec,
    /// Acceleration of the ramps between set points, rad/s² (default 2000).
    #[serde(default = "default_accel")]
    pub accel: f64,
    /// Set points in order, starting from rest; the last speed is held afterwards.
    pub profile: Vec<SpeedStep>,
}

impl Validate for SpeedLoopSpec {
    fn validate(&self) -> Result<(), FieldError> {
        positive("bandwidth_hz", self.bandwidth_hz, "crossover in Hz")?;
        positive("accel", self.accel, "ramp acceleration in rad/s²")?;
        if self.profile.is_empty() {
            return Err(FieldError::new(
                "profile",
                "must list at least one set point `(speed: .., hold: ..)`",
            ));
        }
        for (k, s) in self.profile.iter().enumerate() {
            finite(&format!("profile[{k}].speed"), s.speed, "speed in rad/s")?;
            if !(s.hold.is_finite() && s.hold >= 0.0) {
                return Err(FieldError::new(
                    format!("profile[{k}].hold"),
                    format!("must be a non-negative time in s, got {}", s.hold),
                ));
            }
        }
        if matches!(self.estimator, EstimatorSpec::Period { .. }) {
            return Err(FieldError::new(
                "estimator",
                "Period needs encoder edge times, which the speed loop does not take; use FilteredDifference, LeastSquares, TrackingLoop or Observer",
            ));
        }
        Ok(())
    }
}

/// What the speed loop assumes of the rig it drives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedLoopPlant {
    /// Inertia the gains are computed for, kg·m² (a guess is enough: a larger real inertia
    /// only lowers the crossover).
    pub j: f64,
    /// Actuator torque constant, N·m/A.
    pub kt: f64,
    /// Current limit, A (the command is clamped to ±this).
    pub i_limit: f64,
    /// Encoder quantum, rad per count.
    pub q: f64,
    /// Sample period, s.
    pub dt: f64,
}

impl SpeedLoopPlant {
    /// The plant of a rig file: actuator + far-side inertia of the file, the actuator's Kt,
    /// the smaller of the amplifier's and the motor's current limits, the encoder quantum.
    pub fn from_rig(rig: &RigParams, dt: f64) -> SpeedLoopPlant {
        SpeedLoopPlant {
            j: rig.actuator.j + rig.far_inertia(),
            kt: rig.actuator.kt,
            i_limit: rig.actuator_amp.i_limit.min(rig.actuator.i_max),
            q: 2.0 * PI / (4.0 * rig.encoder.cpr as f64),
            dt,
        }
    }
}

/// The speed reference of a profile: piecewise constant speeds joined by ramps.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedProfile {
    steps: Vec<SpeedStep>,
    accel: f64,
    /// Start time of each step's ramp, s (one more entry: the end of the last hold).
    starts: Vec<f64>,
}

impl SpeedProfile {
    /// Profile of `steps` from rest, ramps at `accel` (rad/s², > 0).
    pub fn new(steps: &[SpeedStep], accel: f64) -> SpeedProfile {
        let mut starts = Vec::with_capacity(steps.len() + 1);
        let (mut t, mut w) = (0.0, 0.0);
        for s in steps {
            starts.push(t);
            t += (s.speed - w).abs() / accel + s.hold;
            w = s.speed;
        }
        starts.push(t);
        SpeedProfile {
            steps: steps.to_vec(),
            accel,
            starts,
        }
    }

    /// Time at which the last hold ends, s (the last speed is held after it).
    pub fn duration(&self) -> f64 {
        *self.starts.last().unwrap_or(&0.0)
    }

    /// Time interval `(from, to)` (s) during which step `k` holds its speed (after its ramp).
    pub fn hold_interval(&self, k: usize) -> Option<(f64, f64)> {
        let s = self.steps.get(k)?;
        let prev = if k == 0 { 0.0 } else { self.steps[k - 1].speed };
        let from = self.starts[k] + (s.speed - prev).abs() / self.accel;
        Some((from, from + s.hold))
    }

    /// Reference speed (rad/s) and acceleration (rad/s²) at time `t` (s).
    pub fn reference(&self, t: f64) -> (f64, f64) {
        if self.steps.is_empty() || t < 0.0 {
            return (0.0, 0.0);
        }
        let k = match self.starts.iter().rposition(|&s| s <= t) {
            Some(k) if k < self.steps.len() => k,
            _ => return (self.steps[self.steps.len() - 1].speed, 0.0),
        };
        let prev = if k == 0 { 0.0 } else { self.steps[k - 1].speed };
        let target = self.steps[k].speed;
        let dw = self.accel * (t - self.starts[k]);
        if dw >= (target - prev).abs() {
            (target, 0.0)
        } else {
            let s = (target - prev).signum();
            (prev + s * dw, s * self.accel)
        }
    }
}

/// Inputs of one speed-loop cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SpeedLoopInput {
    /// Sample time, s.
    pub t: f64,
    /// Encoder angle, rad (count × quantum).
    pub theta: f64,
    /// Extra current added to the loop's output before the clamp (an excitation), A.
    pub i_extra: f64,
}

/// Result of one speed-loop cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SpeedLoopOutput {
    /// Current command, A, clamped to ±`i_limit`.
    pub i: f64,
    /// Reference speed, rad/s.
    pub omega_ref: f64,
    /// Estimated speed, rad/s.
    pub omega: f64,
    /// PI part of the command (proportional + integral), A.
    pub i_pi: f64,
    /// True when the command was clamped.
    pub saturated: bool,
}

/// A running speed loop.
#[derive(Clone, Debug)]
pub struct SpeedLoop {
    profile: SpeedProfile,
    plant: SpeedLoopPlant,
    estimator: Estimator,
    kp: f64,
    ki: f64,
    integ: f64,
    last_i: f64,
}

impl SpeedLoop {
    /// Builds the loop for `spec` (validated by the caller) on `plant`.
    pub fn new(spec: &SpeedLoopSpec, plant: SpeedLoopPlant) -> SpeedLoop {
        let wc = 2.0 * PI * spec.bandwidth_hz;
        let kp = wc * plant.j / plant.kt;
        SpeedLoop {
            profile: SpeedProfile::new(&spec.profile, spec.accel),
            plant,
            estimator: spec
                .estimator
                .build(plant.dt, plant.q, ObserverPlant { j: plant.j }),
            kp,
            ki: kp * wc / 4.0,
            integ: 0.0,
            last_i: 0.0,
        }
    }

    /// The reference profile.
    pub fn profile(&self) -> &SpeedProfile {
        &self.profile
    }

    /// Proportional gain, A per rad/s.
    pub fn kp(&self) -> f64 {
        self.kp
    }

    /// Integral gain, A per rad.
    pub fn ki(&self) -> f64 {
        self.ki
    }

    /// One cycle: the current command for the angle sampled at `input.t`.
    pub fn step(&mut self, input: &SpeedLoopInput) -> SpeedLoopOutput {
        let p = self.plant;
        let est = self.estimator.update(&Measurement {
            t: input.t,
            theta: input.theta,
            edge_time: 0.0,
            torque: p.kt * self.last_i,
        });
        let (w_ref, a_ref) = self.profile.reference(input.t);
        let e = w_ref - est.omega;
        let ff = p.j * a_ref / p.kt;
        let unclamped = ff + self.kp * e + self.integ + input.i_extra;
        let lim = p.i_limit;
        let winding = (unclamped > lim && e > 0.0) || (unclamped < -lim && e < 0.0);
        if !winding {
            self.integ += self.ki * e * p.dt;
        }
        let i_pi = self.kp * e + self.integ;
        let i = (ff + i_pi + input.i_extra).clamp(-lim, lim);
        self.last_i = i;
        SpeedLoopOutput {
            i,
            omega_ref: w_ref,
            omega: est.omega,
            i_pi,
            saturated: unclamped.abs() > lim,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant() -> SpeedLoopPlant {
        SpeedLoopPlant {
            j: 1e-5,
            kt: 0.0373,
            i_limit: 5.0,
            q: 2.0 * PI / 2000.0,
            dt: 1e-3,
        }
    }

    #[test]
    fn profile_ramps_and_holds() {
        let steps = [
            SpeedStep {
                speed: 100.0,
                hold: 1.0,
            },
            SpeedStep {
                speed: -100.0,
                hold: 0.5,
            },
        ];
        let p = SpeedProfile::new(&steps, 1000.0);
        // Ramp 0 → 100 takes 0.1 s, hold 1 s; ramp 100 → −100 takes 0.2 s, hold 0.5 s.
        assert!((p.duration() - 1.8).abs() < 1e-12);
        assert_eq!(p.reference(0.05), (50.0, 1000.0));
        assert_eq!(p.reference(0.5), (100.0, 0.0));
        let (w, a) = p.reference(1.2);
        assert!((w - 0.0).abs() < 1e-9 && a == -1000.0, "{w} {a}");
        assert_eq!(p.reference(5.0), (-100.0, 0.0));
        assert_eq!(p.hold_interval(1), Some((1.3, 1.8)));
        assert_eq!(p.hold_interval(2), None);
    }

    /// On a rigid inertia with viscous friction, driven in closed form per cycle, the loop
    /// reaches the set point with zero steady error (integral action) and the steady current
    /// equals the friction torque over Kt.
    #[test]
    fn pi_reaches_the_set_point_and_holds_friction() {
        let (j, b, kt, dt) = (1e-5, 5e-6, 0.0373, 1e-3);
        let spec = SpeedLoopSpec {
            bandwidth_hz: 5.0,
            estimator: EstimatorSpec::FilteredDifference { cutoff_hz: 0.0 },
            accel: 2000.0,
            profile: vec![SpeedStep {
                speed: 50.0,
                hold: 10.0,
            }],
        };
        spec.validate().unwrap();
        let mut sl = SpeedLoop::new(&spec, SpeedLoopPlant { j, ..plant() });
        let (mut th, mut w) = (0.0, 0.0);
        let mut out = SpeedLoopOutput::default();
        for k in 0..4000 {
            out = sl.step(&SpeedLoopInput {
                t: k as f64 * dt,
                theta: th,
                i_extra: 0.0,
            });
            // Exact ZOH step of J ω' = Kt i − B ω.
            let tau = j / b;
            let w_inf = kt * out.i / b;
            let e = (-dt / tau).exp();
            let w1 = w_inf + (w - w_inf) * e;
            th += w_inf * dt + (w - w_inf) * tau * (1.0 - e);
            w = w1;
        }
        // After 4 s (many integral time constants) the error is below 0.1 rad/s and the
        // current is B ω / Kt within 1 %.
        assert!((w - 50.0).abs() < 0.1, "ω = {w}");
        assert!(
            (out.i / (b * 50.0 / kt) - 1.0).abs() < 0.01,
            "i = {}",
            out.i
        );
    }

    #[test]
    fn clamp_and_anti_windup() {
        let spec = SpeedLoopSpec {
            bandwidth_hz: 20.0,
            estimator: EstimatorSpec::FilteredDifference { cutoff_hz: 0.0 },
            accel: 1e9,
            profile: vec![SpeedStep {
                speed: 1000.0,
                hold: 1.0,
            }],
        };
        let mut sl = SpeedLoop::new(
            &spec,
            SpeedLoopPlant {
                i_limit: 0.5,
                ..plant()
            },
        );
        // The shaft is held (θ = 0): the command saturates and the integrator must not grow.
        let mut last = SpeedLoopOutput::default();
        for k in 0..1000 {
            last = sl.step(&SpeedLoopInput {
                t: k as f64 * 1e-3,
                theta: 0.0,
                i_extra: 0.3,
            });
        }
        assert_eq!(last.i, 0.5);
        assert!(last.saturated);
        // The integrator never ran: the error was 0 at t = 0 (the reference starts from
        // rest) and the command was beyond the limit in the error's direction ever after.
        assert!((last.i_pi - sl.kp() * 1000.0).abs() < 1e-9, "{last:?}");
        assert!(sl.ki() > 0.0);
    }

    #[test]
    fn spec_validation_names_fields() {
        let mut spec = SpeedLoopSpec {
            bandwidth_hz: 5.0,
            estimator: default_estimator(),
            accel: 2000.0,
            profile: vec![],
        };
        assert!(spec.validate().unwrap_err().to_string().contains("profile"));
        spec.profile.push(SpeedStep {
            speed: 1.0,
            hold: -1.0,
        });
        assert!(
            spec.validate()
                .unwrap_err()
                .to_string()
                .contains("profile[0].hold")
        );
        spec.profile[0].hold = 1.0;
        spec.estimator = EstimatorSpec::Period { cutoff_hz: 100.0 };
        assert!(
            spec.validate()
                .unwrap_err()
                .to_string()
                .contains("estimator")
        );
    }
}
