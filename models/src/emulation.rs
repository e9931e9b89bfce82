//! Emulation laws: the load-motor current that makes the far side of the rig behave like a
//! load that is not there.
//!
//! Notation: actuator J₁, B₁, T_c1 (Coulomb), Kt₁; emulator (load) motor J₂, B₂, T_c2, Kt₂;
//! virtual load J_L and `T_L(t, θ, ω)` (its torque without the inertial term, any
//! [`Load`]: inertia, fan, friction, active, wheel, sums). `f₂(ω) = B₂ω + T_c2·tanh(ω/ω_s)`
//! is the emulator motor's own friction as the load model compensates it.
//!
//! * **Inverse dynamics** (the paper): `i₂ = ((J₂ − J_L)·α̂ + f₂(ω̂) − T_L(ω̂))/Kt₂` with α̂, ω̂
//!   from an estimator on the emulator motor's encoder. With raw differencing (ω̂, α̂ both
//!   backward differences, the command held over the next cycle) the rigid loop is
//!   `a_k = −(k/2)(a_{k−1} + a_{k−2})`, `k = (J_L − J₂)/(J₁ + J₂)`: stable only for
//!   −1 < k < 2 (DESIGN's rule of thumb |k| < 1 is the conservative half), with torque noise
//!   of order (J_L − J₂)·q/T² from quantisation. [`stability`] checks any setting by
//!   simulation; `hil check` rejects unstable settings.
//! * **Model following** (Akpolat, Asher & Clare 1999): a reference model of actuator +
//!   virtual load, `(J₁ + J_L)·dω_ref/dt = Kt₁·i₁ − B₁ω_ref − T_c1(ω_ref) − T_L(ω_ref)`,
//!   driven by the measured actuator current i₁, gives ω_ref; the load current is the
//!   feed-forward `((J₂ − J_L)·α_ref + f₂(ω_ref) − T_L(ω_ref))/Kt₂` plus a PI on
//!   `ω_ref − ω̂₂` (gain for a crossover `bandwidth_hz` on the rig inertia J₁ + J₂, integral
//!   zero at a quarter of it, conditional-integration anti-windup), clamped to the current
//!   limit. No differentiation of the encoder is needed for the feed-forward.
//!
//! Timing: the sensors of cycle k carry i₁(t_k), the actuator current over the cycle that
//! has just ended; the reference model and the observer integrate that interval with it.

use crate::estimate::{Estimate, Estimator, EstimatorSpec, Measurement, ObserverPlant};
use crate::load::{Load, LoadSpec};
use crate::motor::MotorParams;
use serde::{Deserialize, Serialize};

fn default_true() -> bool {
    true
}
fn default_comp_speed() -> f64 {
    0.5
}
fn default_mf_estimator() -> EstimatorSpec {
    EstimatorSpec::Observer { bandwidth_hz: 40.0 }
}
fn default_mf_bandwidth() -> f64 {
    40.0
}
fn default_substeps() -> u32 {
    10
}

/// An emulation law, as written in graph files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum LawSpec {
    /// The paper's inverse dynamics with the emulator motor's own J and B (and Coulomb
    /// friction) compensated.
    InverseDynamics {
        /// Source of ω̂ and α̂.
        #[serde(default)]
        estimator: EstimatorSpec,
        /// Compensate the emulator motor's Coulomb friction (default true).
        #[serde(default = "default_true")]
        compensate_coulomb: bool,
        /// Speed scale of the sign function used for that compensation, rad/s (default 0.5).
        #[serde(default = "default_comp_speed")]
        coulomb_speed: f64,
    },
    /// Model following: reference model of actuator + virtual load driven by the measured
    /// actuator current; feed-forward plus PI on the speed error.
    ModelFollowing {
        /// Source of ω̂₂ for the PI (default `Observer(bandwidth_hz: 40)`).
        #[serde(default = "default_mf_estimator")]
        estimator: EstimatorSpec,
        /// Crossover of the speed loop, Hz (default 40).
        #[serde(default = "default_mf_bandwidth")]
        bandwidth_hz: f64,
        /// Use the feed-forward (default true; false = PI only).
        #[serde(default = "default_true")]
        feedforward: bool,
        /// Speed scale of the sign function of the Coulomb compensation, rad/s (default 0.5).
        #[serde(default = "default_comp_speed")]
        coulomb_speed: f64,
        /// Integration substeps of the reference model per cycle (default 10).
        #[serde(default = "default_substeps")]
        substeps: u32,
    },
}

impl Default for LawSpec {
    fn default() -> Self {
        LawSpec::InverseDynamics {
            estimator: EstimatorSpec::default(),
            compensate_coulomb: true,
            coulomb_speed: default_comp_speed(),
        }
    }
}

impl LawSpec {
    /// The estimator the law uses.
    pub fn estimator(&self) -> &EstimatorSpec {
        match self {
            LawSpec::InverseDynamics { estimator, .. }
            | LawSpec::ModelFollowing { estimator, .. } => estimator,
        }
    }

    /// Checks the settings; the message says what would be valid.
    pub fn validate(&self, dt: f64) -> Result<(), String> {
        self.estimator().validate(dt)?;
        let cs = match *self {
            LawSpec::InverseDynamics { coulomb_speed, .. } => coulomb_speed,
            LawSpec::ModelFollowing {
                coulomb_speed,
                bandwidth_hz,
                substeps,
                ..
            } => {
                if !(bandwidth_hz.is_finite() && bandwidth_hz > 0.0 && bandwidth_hz * dt <= 0.15) {
                    return Err(format!(
                        "`bandwidth_hz` of the speed loop must be above 0 and at most {} Hz (0.15/T) at this rate, got {bandwidth_hz}",
                        0.15 / dt
                    ));
                }
                if !(1..=1000).contains(&substeps) {
                    return Err(format!("`substeps` must be 1 to 1000, got {substeps}"));
                }
                coulomb_speed
            }
        };
        if !(cs.is_finite() && cs > 0.0) {
            return Err(format!(
                "`coulomb_speed` must be a positive speed in rad/s (e.g. 0.5), got {cs}"
            ));
        }
        Ok(())
    }
}

/// Inputs of one emulation step, from the rig's sensors.
#[derive(Debug, Clone, Copy, Default)]
pub struct EmulationInput {
    /// Model time, s.
    pub t: f64,
    /// Actuator encoder count.
    pub count1: i64,
    /// Emulator-motor encoder count.
    pub count2: i64,
    /// Measured actuator current, A.
    pub i1: f64,
    /// Time of the last emulator-motor encoder edge, s.
    pub edge_time2: f64,
}

/// Output of one emulation step.
#[derive(Debug, Clone, Copy, Default)]
pub struct EmulationOutput {
    /// Load-motor current command, A.
    pub i: f64,
    /// The estimate used, rad, rad/s, rad/s².
    pub estimate: Estimate,
    /// Torque the virtual load exerts (resisting), J_L·α + T_L, N·m.
    pub torque_ref: f64,
    /// Reference speed (model following; the estimate for inverse dynamics), rad/s.
    pub omega_ref: f64,
    /// Feed-forward part of the current, A.
    pub i_ff: f64,
    /// Feedback (PI) part of the current, A.
    pub i_fb: f64,
}

/// What the emulator knows of the rig.
#[derive(Debug, Clone)]
pub struct EmulatorRig {
    /// The actuator's identified parameters.
    pub actuator: MotorParams,
    /// The emulator motor's identified parameters.
    pub motor: MotorParams,
    /// Current limit of the emulator motor (its amplifier's and its own), A.
    pub i_limit: f64,
    /// Encoder resolution, rad/count.
    pub q: f64,
    /// Cycle period, s.
    pub dt: f64,
}

impl EmulatorRig {
    /// What a load model knows of the rig from its rig file, at cycle period `dt` (s):
    /// `None` when the file has no load motor with its amplifier.
    pub fn from_rig(rig: &crate::rig::RigParams, dt: f64) -> Option<EmulatorRig> {
        let motor = rig.load_motor.clone()?;
        let amp = rig.load_motor_amp.as_ref()?;
        Some(EmulatorRig {
            i_limit: motor.i_max.min(amp.i_limit),
            actuator: rig.actuator.clone(),
            motor,
            q: crate::encoder::Encoder::new(&rig.encoder).q(),
            dt,
        })
    }
}

/// Reference model of actuator + virtual load.
struct Reference {
    j: f64,
    theta: f64,
    omega: f64,
    alpha: f64,
    t: f64,
    substeps: u32,
}

/// A running emulation law.
pub struct Emulator {
    law: LawSpec,
    load: Box<dyn Load + Send>,
    rig: EmulatorRig,
    estimator: Estimator,
    reference: Option<Reference>,
    integ: f64,
    kp: f64,
    ki: f64,
    last_i: f64,
    last_omega: f64,
    started: bool,
}

fn smooth_sign(omega: f64, speed: f64) -> f64 {
    (omega / speed).tanh()
}

impl Emulator {
    /// `law`: the law; `load`: the virtual load; `rig`: what the emulator knows of the rig.
    pub fn new(law: &LawSpec, load: Box<dyn Load + Send>, rig: EmulatorRig) -> Self {
        let j_rig = rig.actuator.j + rig.motor.j;
        let estimator = law
            .estimator()
            .build(rig.dt, rig.q, ObserverPlant { j: j_rig });
        let (reference, kp, ki) = match *law {
            LawSpec::InverseDynamics { .. } => (None, 0.0, 0.0),
            LawSpec::ModelFollowing {
                bandwidth_hz,
                substeps,
                ..
            } => {
                let wc = 2.0 * std::f64::consts::PI * bandwidth_hz;
                let kp = wc * j_rig / rig.motor.kt;
                (
                    Some(Reference {
                        j: rig.actuator.j + load.inertia(),
                        theta: 0.0,
                        omega: 0.0,
                        alpha: 0.0,
                        t: 0.0,
                        substeps: substeps.max(1),
                    }),
                    kp,
                    kp * wc / 4.0,
                )
            }
        };
        Emulator {
            law: *law,
            load,
            rig,
            estimator,
            reference,
            integ: 0.0,
            kp,
            ki,
            last_i: 0.0,
            last_omega: 0.0,
            started: false,
        }
    }

    /// Known torque on the rig over the last cycle for the observer: actuator and emulator
    /// motor torques minus their modelled friction at the last speed estimate, N·m.
    fn known_torque(&self, i1: f64) -> f64 {
        let (a, m) = (&self.rig.actuator, &self.rig.motor);
        let w = self.last_omega;
        let s = smooth_sign(w, default_comp_speed());
        a.kt * i1 + m.kt * self.last_i - (a.b + m.b) * w - (a.coulomb + m.coulomb) * s
    }

    /// Emulates `load` from the next step on (a parameter changed while running); the
    /// estimator and the speed loop keep their state.
    pub fn set_load(&mut self, load: Box<dyn Load + Send>) {
        if let Some(r) = &mut self.reference {
            r.j = self.rig.actuator.j + load.inertia();
        }
        self.load = load;
    }

    /// One step: the current command for the inputs of this cycle, clamped to the limit.
    pub fn step(&mut self, input: &EmulationInput) -> EmulationOutput {
        let m = Measurement {
            t: input.t,
            theta: input.count2 as f64 * self.rig.q,
            edge_time: input.edge_time2,
            torque: self.known_torque(input.i1),
        };
        let est = self.estimator.update(&m);
        let jl = self.load.inertia();
        let mot = self.rig.motor.clone();
        let lim = self.rig.i_limit;
        let out = match self.law {
            LawSpec::InverseDynamics {
                compensate_coulomb,
                coulomb_speed,
                ..
            } => {
                let t_load = self.load.torque(input.t, est.theta, est.omega);
                let mut own = mot.b * est.omega;
                if compensate_coulomb {
                    own += mot.coulomb * smooth_sign(est.omega, coulomb_speed);
                }
                let i = ((mot.j - jl) * est.alpha + own - t_load) / mot.kt;
                EmulationOutput {
                    i: i.clamp(-lim, lim),
                    estimate: est,
                    torque_ref: jl * est.alpha + t_load,
                    omega_ref: est.omega,
                    i_ff: i,
                    i_fb: 0.0,
                }
            }
            LawSpec::ModelFollowing {
                feedforward,
                coulomb_speed,
                ..
            } => {
                let dt = self.rig.dt;
                let a = self.rig.actuator.clone();
                let r = self
                    .reference
                    .as_mut()
                    .expect("model following has a reference");
                if self.started {
                    // Linearly implicit Euler substeps over the cycle that just ended.
                    let n = r.substeps;
                    let h = dt / n as f64;
                    let w0 = r.omega;
                    let drive = a.kt * input.i1;
                    for _ in 0..n {
                        let w = r.omega;
                        let tl = self.load.torque(r.t, r.theta, w);
                        let f = drive - a.friction(w) - tl;
                        let c = (w / a.coulomb_speed).tanh();
                        let slope = a.b
                            + a.coulomb / a.coulomb_speed * (1.0 - c * c)
                            + self.load.damping(w);
                        let dw = h * f / (r.j + h * slope);
                        r.theta += h * (w + 0.5 * dw);
                        r.omega = w + dw;
                        r.t += h;
                    }
                    r.alpha = (r.omega - w0) / dt;
                } else {
                    r.theta = est.theta;
                    r.t = input.t;
                }
                r.t = input.t;
                let (w, al, th) = (r.omega, r.alpha, r.theta);
                let t_load = self.load.torque(input.t, th, w);
                let i_ff = if feedforward {
                    ((mot.j - jl) * al + mot.b * w + mot.coulomb * smooth_sign(w, coulomb_speed)
                        - t_load)
                        / mot.kt
                } else {
                    0.0
                };
                let e = w - est.omega;
                let unclamped = i_ff + self.kp * e + self.integ;
                let saturated_same_way =
                    (unclamped > lim && e > 0.0) || (unclamped < -lim && e < 0.0);
                if !saturated_same_way {
                    self.integ += self.ki * e * dt;
                }
                let i_fb = self.kp * e + self.integ;
                EmulationOutput {
                    i: (i_ff + i_fb).clamp(-lim, lim),
                    estimate: est,
                    torque_ref: jl * al + t_load,
                    omega_ref: w,
                    i_ff,
                    i_fb,
                }
            }
        };
        self.started = true;
        self.last_i = out.i;
        self.last_omega = est.omega;
        out
    }
}

/// Outcome of [`stability`].
#[derive(Debug, Clone, PartialEq)]
pub struct Stability {
    /// k = (J_L − J₂)/(J₁ + J₂).
    pub k: f64,
    /// Whether the simulated closed loop stayed bounded.
    pub stable: bool,
    /// Peak |ω| of the linearised loop after a 10 mN·m torque pulse, rad/s.
    pub peak_speed: f64,
}

/// Checks a law on the linearised rig (rigid shaft, no Coulomb friction, no quantisation):
/// a 10 ms, 10 mN·m actuator torque pulse, then 2 s of free motion. Unstable when the speed
/// grows beyond 100× the bound of a passive load, or the oscillation in the last 0.2 s is
/// not decaying. Deterministic and takes a few milliseconds.
pub fn stability(law: &LawSpec, load: &LoadSpec, rig: &EmulatorRig) -> Result<Stability, String> {
    let mut lin = rig.clone();
    lin.actuator.coulomb = 0.0;
    lin.motor.coulomb = 0.0;
    lin.i_limit = f64::INFINITY;
    lin.q = 1e-12; // effectively unquantised
    let built = load
        .build(std::path::Path::new("."))
        .map_err(|e| e.to_string())?;
    let jl = built.inertia();
    let (j1, j2) = (rig.actuator.j, rig.motor.j);
    let k = (jl - j2) / (j1 + j2);
    let mut emu = Emulator::new(law, built, lin.clone());
    let dt = rig.dt;
    let j = j1 + j2;
    let b = rig.actuator.b + rig.motor.b;
    let pulse = 0.01;
    let bound = 100.0 * pulse * 0.01 / j1; // 100× the speed the pulse gives the actuator alone
    let n = (2.0 / dt).ceil() as usize;
    let (mut th, mut w) = (0.0f64, 0.0f64);
    let mut peak = 0.0f64;
    let mut tail = Vec::new();
    for kk in 0..n {
        let t = kk as f64 * dt;
        let tq1 = if t < 0.01 { pulse } else { 0.0 };
        let i1 = tq1 / rig.actuator.kt;
        let out = emu.step(&EmulationInput {
            t,
            count1: (th / lin.q).floor() as i64,
            count2: (th / lin.q).floor() as i64,
            i1,
            edge_time2: t,
        });
        // Exact ZOH for J ω' = T − B ω over the cycle.
        let torque = tq1 + rig.motor.kt * out.i;
        let (wn, dth) = if b > 0.0 {
            let e = (-b / j * dt).exp();
            let wi = torque / b;
            (wi + (w - wi) * e, wi * dt + (w - wi) * (1.0 - e) * j / b)
        } else {
            (w + torque / j * dt, w * dt + 0.5 * torque / j * dt * dt)
        };
        th += dth;
        w = wn;
        if !w.is_finite() || w.abs() > bound {
            return Ok(Stability {
                k,
                stable: false,
                peak_speed: w.abs(),
            });
        }
        peak = peak.max(w.abs());
        if kk + 400 >= n {
            tail.push(w);
        }
    }
    // Oscillation (deviation from the mean) in the last 0.4 s: the second half must not
    // exceed the first.
    let half = tail.len() / 2;
    let dev = |s: &[f64]| {
        let mean = s.iter().sum::<f64>() / s.len() as f64;
        s.iter().map(|x| (x - mean).abs()).fold(0.0, f64::max)
    };
    let (d1, d2) = (dev(&tail[..half]), dev(&tail[half..]));
    let stable = d2 <= d1 * 1.01 + 1e-9 * peak.max(1.0);
    Ok(Stability {
        k,
        stable,
        peak_speed: peak,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::EstimatorSpec;

    fn rig() -> EmulatorRig {
        EmulatorRig {
            actuator: MotorParams::pittman_9232(),
            motor: MotorParams::pittman_9232(),
            i_limit: 5.0,
            q: 2.0 * std::f64::consts::PI / 2000.0,
            dt: 1e-3,
        }
    }

    fn raw_id() -> LawSpec {
        LawSpec::InverseDynamics {
            estimator: EstimatorSpec::FilteredDifference { cutoff_hz: 0.0 },
            compensate_coulomb: true,
            coulomb_speed: 0.5,
        }
    }

    /// Raw differencing: stable for −1 < k < 2 (k = (J_L − J₂)/(J₁ + J₂)), unstable beyond.
    #[test]
    fn raw_inverse_dynamics_stable_for_k_between_minus_1_and_2() {
        let r = rig();
        let j12 = r.actuator.j + r.motor.j;
        for (k, expect) in [
            (-0.19, true),
            (0.8, true),
            (1.2, true),
            (1.9, true),
            (2.1, false),
            (3.0, false),
        ] {
            let jl = r.motor.j + k * j12;
            let load = LoadSpec::Inertia { j: jl, b: 0.0 };
            let s = stability(&raw_id(), &load, &r).unwrap();
            assert_eq!(s.stable, expect, "k = {k}: {s:?}");
        }
    }

    /// Model following stays stable from 0.5× to 10× the load motor's inertia.
    #[test]
    fn model_following_is_stable_over_the_sweep() {
        let r = rig();
        let law = LawSpec::ModelFollowing {
            estimator: EstimatorSpec::Observer { bandwidth_hz: 40.0 },
            bandwidth_hz: 40.0,
            feedforward: true,
            coulomb_speed: 0.5,
            substeps: 10,
        };
        for f in [0.5, 1.0, 2.0, 5.0, 10.0] {
            let load = LoadSpec::Inertia {
                j: f * r.motor.j,
                b: 1e-6,
            };
            let s = stability(&law, &load, &r).unwrap();
            assert!(s.stable, "{f}×: {s:?}");
        }
    }

    /// In-process closed loop exactly as the runtime schedules it (sense → stimulus and
    /// load model → actuate with the commands held over the cycle). Returns true ω₁.
    pub(crate) fn closed_loop(
        rig_file: &str,
        law: Option<(&LawSpec, &LoadSpec)>,
        td: &crate::signal::SignalSpec,
        duration: f64,
    ) -> Vec<f64> {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../params");
        let p = crate::rig::RigParams::load(&dir.join(rig_file)).unwrap();
        let mut rig = crate::rig::Rig::new(&p, &dir).unwrap();
        let dt = 1e-3;
        let mut sig = td.build(&dir).unwrap();
        let mut emu = law.map(|(l, load)| {
            let er = EmulatorRig::from_rig(&p, dt).unwrap();
            Emulator::new(l, load.build(&dir).unwrap(), er)
        });
        let n = (duration / dt).round() as usize;
        let mut w = Vec::with_capacity(n);
        for k in 0..n {
            let t = k as f64 * dt;
            let s = rig.sense();
            w.push(s.omega1);
            let u1 = sig.value(t).clamp(-5.0, 5.0);
            let i2 = match &mut emu {
                Some(e) => {
                    e.step(&EmulationInput {
                        t,
                        count1: s.count1,
                        count2: s.count2,
                        i1: s.i1,
                        edge_time2: s.edge_time2,
                    })
                    .i
                }
                None => 0.0,
            };
            rig.step(
                &crate::rig::RigInput {
                    u1,
                    u2: i2.clamp(-5.0, 5.0),
                },
                dt,
            );
        }
        w
    }

    fn rms_pct(a: &[f64], b: &[f64]) -> (f64, f64) {
        let lo = a.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = a.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let n = a.len().min(b.len());
        let ms = (0..n).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>() / n as f64;
        let mx = (0..n).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max);
        (100.0 * ms.sqrt() / (hi - lo), 100.0 * mx / (hi - lo))
    }

    fn paper_td() -> crate::signal::SignalSpec {
        ron::from_str(
            "Sum([Chirp(f0: 0.5, f1: 20.0, duration: 6.0, amplitude: 0.2), \
             Step(time: 6.0, amplitude: 0.25), Step(time: 6.5, amplitude: -0.5), \
             Step(time: 7.0, amplitude: 0.25)])",
        )
        .unwrap()
    }

    #[test]
    #[ignore = "tuning printout"]
    fn tune_paper() {
        let td = paper_td();
        let real = closed_loop("rig_real_load_noisy.ron", None, &td, 8.0);
        let lo = real.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = real.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        eprintln!("real range {lo:.1} .. {hi:.1}");
        let load = LoadSpec::Inertia { j: 2e-6, b: 1e-6 };
        let none = closed_loop("rig_emulated_load_noisy.ron", None, &td, 8.0);
        eprintln!("no emulation: {:?}", rms_pct(&real, &none));
        let mut laws = vec![];
        for est in [
            EstimatorSpec::FilteredDifference { cutoff_hz: 0.0 },
            EstimatorSpec::FilteredDifference { cutoff_hz: 50.0 },
            EstimatorSpec::LeastSquares { window: 10 },
            EstimatorSpec::TrackingLoop { bandwidth_hz: 30.0 },
            EstimatorSpec::Observer { bandwidth_hz: 40.0 },
            EstimatorSpec::Period { cutoff_hz: 50.0 },
        ] {
            laws.push(LawSpec::InverseDynamics {
                estimator: est,
                compensate_coulomb: true,
                coulomb_speed: 0.5,
            });
            for bw in [20.0, 40.0, 80.0] {
                laws.push(LawSpec::ModelFollowing {
                    estimator: est,
                    bandwidth_hz: bw,
                    feedforward: true,
                    coulomb_speed: 0.5,
                    substeps: 10,
                });
            }
        }
        for law in laws {
            let emu = closed_loop("rig_emulated_load_noisy.ron", Some((&law, &load)), &td, 8.0);
            eprintln!("{law:?}: rms/max % {:?}", rms_pct(&real, &emu));
        }
    }
}
