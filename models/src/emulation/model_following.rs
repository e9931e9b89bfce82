//! Model following: a reference model of actuator + virtual load driven by the measured
//! actuator current; the load motor tracks its speed with feed-forward plus PI.
//!
//! The reference, `(J₁ + J_L)·dω_ref/dt = Kt₁·i₁ − B₁ω_ref − T_c1·tanh(ω_ref/ω_c1) −
//! T_L(ω_ref)`, is integrated with linearly implicit Euler substeps (the Coulomb slope
//! T_c1/ω_c1 is far too stiff for explicit steps at 1 kHz); it sticks and slides as the real
//! rig would. [`LawSpec::ModelFollowing`] is the original law: feed-forward
//! `((J₂ − J_L)·α_ref + B₂ω_ref + T_c2·tanh(ω_ref/0.5) − T_L(ω_ref))/Kt₂` from the cycle
//! that has just been integrated. [`LawSpec::AdaptiveModelFollowing`] changes four things:
//!
//! 1. *Friction at reversals*: the load motor's Coulomb compensation is `T_c2·σ_ref` with
//!    σ_ref = tanh(ω_ref/ω_c1) the reference's own Coulomb fraction. Sliding, σ_ref = ±1;
//!    at rest it is the fraction of T_c1 the reference's static friction is holding, so the
//!    emulated shaft (static friction T_c1 + T_c2) breaks away and sticks exactly when the
//!    reference does ([`super::friction`] has the algebra).
//! 2. *Feed-forward for the coming cycle, and its debt*: the reference is stepped once more
//!    (the current held) and the feed-forward is the mean torque of that predicted cycle,
//!    `((J₂ − J_L)·α̂ + B₂·ω̄ + T_c2·σ̄ − T̄_L)/Kt₂`. The load model learns the actuator
//!    current of a cycle only at its end, so each cycle's feed-forward misses the change of
//!    i₁ over it; once the committed reference has integrated that cycle with the measured
//!    current, the torque it needed minus the feed-forward it got is added to the next
//!    cycle (a dead-beat correction computed from the model, so it adds no measurement
//!    noise of the speed). The speed loop on the measured speed is then only for model
//!    errors and runs slow (10 Hz by default): a fast one acting on the one-cycle-late
//!    error reads as a phase lag of the emulated impedance.
//! 3. *Observer*: its known torque is `Kt₁i₁ + Kt₂i₂ − (B₁+B₂)ω̄_ref − (T_c1+T_c2)σ̄_ref`,
//!    the friction the reference says the shaft had, so that the speed estimate does not
//!    chatter at rest (where a speed-based friction model is wrong by the whole reaction).
//! 4. *Adaptation* ([`super::adaptation`]): the rig's totals are identified online and the
//!    reference, feed-forward, gains and observer use them; the virtual load's torques are
//!    multiplied by the estimated torque scale.

use super::adaptation::{RigBelief, RigIdentifier};
use super::{EmulationInput, EmulationOutput, EmulatorRig, LawSpec, smooth_sign};
use crate::estimate::{Estimator, Measurement};
use crate::load::Load;
use crate::motor::MotorParams;

/// Speed of the original law's observer friction model's tanh, rad/s.
const OBSERVER_COULOMB_SPEED: f64 = 0.5;

/// The reference model's state.
#[derive(Debug, Clone)]
struct Reference {
    theta: f64,
    omega: f64,
    alpha: f64,
    t: f64,
    substeps: u32,
}

/// Means over one integrated cycle of the reference.
#[derive(Debug, Clone, Copy, Default)]
struct Interval {
    /// Mean acceleration, rad/s².
    alpha: f64,
    /// Mean speed, rad/s.
    omega: f64,
    /// Mean Coulomb fraction tanh(ω/ω_c1).
    sigma: f64,
    /// Mean virtual-load torque (scaled), N·m.
    load_torque: f64,
}

impl Reference {
    /// Integrates one cycle of `dt` with actuator current `i1` held; `a` the reference's
    /// actuator, `j` its inertia with the load's, `scale` the factor on the load's torques.
    fn advance(
        &mut self,
        a: &MotorParams,
        j: f64,
        scale: f64,
        load: &mut dyn Load,
        i1: f64,
        dt: f64,
    ) -> Interval {
        let n = self.substeps;
        let h = dt / n as f64;
        let w0 = self.omega;
        let drive = a.kt * i1;
        let mut sum = Interval::default();
        for _ in 0..n {
            let w = self.omega;
            let tl = scale * load.torque(self.t, self.theta, w);
            let f = drive - a.friction(w) - tl;
            let c = (w / a.coulomb_speed).tanh();
            let slope = a.b + a.coulomb / a.coulomb_speed * (1.0 - c * c) + scale * load.damping(w);
            let dw = h * f / (j + h * slope);
            let wm = w + 0.5 * dw;
            self.theta += h * wm;
            self.omega = w + dw;
            self.t += h;
            sum.omega += wm;
            sum.sigma += (wm / a.coulomb_speed).tanh();
            sum.load_torque += tl;
        }
        self.alpha = (self.omega - w0) / dt;
        let nf = n as f64;
        Interval {
            alpha: self.alpha,
            omega: sum.omega / nf,
            sigma: sum.sigma / nf,
            load_torque: sum.load_torque / nf,
        }
    }
}

/// |σ| below which the reference is taken to be at rest (held by static friction).
const REST_SIGMA: f64 = 0.99;

/// Cut-off of the low-pass on the Coulomb fraction while the reference is at rest, Hz:
/// there it only holds the shaft, and unfiltered it would copy the measured-current noise.
const REST_FRACTION_HZ: f64 = 20.0;

/// Model-following state between cycles.
pub(super) struct ModelFollowing {
    reference: Reference,
    /// The adaptive variant (else the original law).
    adaptive: bool,
    identifier: Option<RigIdentifier>,
    belief: RigBelief,
    bandwidth_hz: f64,
    feedforward: bool,
    coulomb_speed: f64,
    integ: f64,
    /// Momentum the feed-forward still owes the rig, N·m·s (adaptive variant).
    debt: f64,
    /// Low-passed Coulomb fraction while the reference is at rest, and its filter pole.
    rest_fraction: f64,
    rest_pole: f64,
    was_at_rest: bool,
    last_i: f64,
    last_i_fb: f64,
    last_omega: f64,
    started: bool,
}

impl ModelFollowing {
    pub(super) fn new(law: &LawSpec, load: &dyn Load, rig: &EmulatorRig) -> Self {
        let (bandwidth_hz, feedforward, coulomb_speed, substeps, adaptive, id_hz) = match *law {
            LawSpec::ModelFollowing {
                bandwidth_hz,
                feedforward,
                coulomb_speed,
                substeps,
                ..
            } => (
                bandwidth_hz,
                feedforward,
                coulomb_speed,
                substeps,
                None,
                (0.0, 0.0),
            ),
            LawSpec::AdaptiveModelFollowing {
                bandwidth_hz,
                adapt,
                identification_hz,
                kt_spread,
                substeps,
                ..
            } => (
                bandwidth_hz,
                true,
                1.0,
                substeps,
                Some(adapt),
                (identification_hz, kt_spread),
            ),
            LawSpec::InverseDynamics { .. } => unreachable!("not a model-following law"),
        };
        let _ = load;
        ModelFollowing {
            reference: Reference {
                theta: 0.0,
                omega: 0.0,
                alpha: 0.0,
                t: 0.0,
                substeps: substeps.max(1),
            },
            identifier: adaptive
                .filter(|a| *a)
                .map(|_| RigIdentifier::new(rig, id_hz.0, id_hz.1)),
            adaptive: adaptive.is_some(),
            rest_fraction: 0.0,
            was_at_rest: false,
            rest_pole: (-2.0 * std::f64::consts::PI * REST_FRACTION_HZ * rig.dt).exp(),
            belief: RigBelief::from_rig(rig),
            bandwidth_hz,
            feedforward,
            coulomb_speed,
            integ: 0.0,
            debt: 0.0,
            last_i: 0.0,
            last_i_fb: 0.0,
            last_omega: 0.0,
            started: false,
        }
    }

    /// What the law currently believes of the rig.
    pub(super) fn belief(&self) -> RigBelief {
        self.belief
    }

    /// The reference's actuator as believed (the rig file's regularisation speed).
    fn reference_actuator(&self, rig: &EmulatorRig) -> MotorParams {
        let mut a = rig.actuator.clone();
        a.j = self.belief.j1;
        a.b = self.belief.b1;
        a.coulomb = self.belief.tc1;
        a.kt = self.belief.kt1;
        a
    }

    /// PI on the speed error with conditional-integration anti-windup; returns the feedback
    /// current, A. `unclamped_ff`: the feed-forward current, A.
    fn pi(&mut self, e: f64, i_ff: f64, kp: f64, ki: f64, lim: f64, dt: f64) -> f64 {
        let unclamped = i_ff + kp * e + self.integ;
        let saturated_same_way = (unclamped > lim && e > 0.0) || (unclamped < -lim && e < 0.0);
        if !saturated_same_way {
            self.integ += ki * e * dt;
        }
        kp * e + self.integ
    }

    pub(super) fn step(
        &mut self,
        input: &EmulationInput,
        rig: &EmulatorRig,
        estimator: &mut Estimator,
        load: &mut dyn Load,
    ) -> EmulationOutput {
        if self.adaptive {
            self.step_adaptive(input, rig, estimator, load)
        } else {
            self.step_original(input, rig, estimator, load)
        }
    }

    /// The original law, unchanged.
    fn step_original(
        &mut self,
        input: &EmulationInput,
        rig: &EmulatorRig,
        estimator: &mut Estimator,
        load: &mut dyn Load,
    ) -> EmulationOutput {
        let (a, mot) = (&rig.actuator, &rig.motor);
        let w = self.last_omega;
        let known = a.kt * input.i1 + mot.kt * self.last_i
            - (a.b + mot.b) * w
            - (a.coulomb + mot.coulomb) * smooth_sign(w, OBSERVER_COULOMB_SPEED);
        let est = estimator.update(&Measurement {
            t: input.t,
            theta: input.count2 as f64 * rig.q,
            edge_time: input.edge_time2,
            torque: known,
        });
        let jl = load.inertia();
        let lim = rig.i_limit;
        let dt = rig.dt;
        let r = &mut self.reference;
        if self.started {
            r.advance(a, a.j + jl, 1.0, load, input.i1, dt);
        } else {
            r.theta = est.theta;
            r.t = input.t;
        }
        r.t = input.t;
        let (w, al, th) = (r.omega, r.alpha, r.theta);
        let t_load = load.torque(input.t, th, w);
        let i_ff = if self.feedforward {
            ((mot.j - jl) * al + mot.b * w + mot.coulomb * smooth_sign(w, self.coulomb_speed)
                - t_load)
                / mot.kt
        } else {
            0.0
        };
        let wc = 2.0 * std::f64::consts::PI * self.bandwidth_hz;
        let kp = wc * rig.inertia() / mot.kt;
        let i_fb = self.pi(w - est.omega, i_ff, kp, kp * wc / 4.0, lim, dt);
        let out = EmulationOutput {
            i: (i_ff + i_fb).clamp(-lim, lim),
            estimate: est,
            torque_ref: jl * al + t_load,
            omega_ref: w,
            i_ff,
            i_fb,
        };
        self.started = true;
        self.last_i = out.i;
        self.last_omega = est.omega;
        out
    }

    /// The adaptive variant (module doc, points 1–4).
    fn step_adaptive(
        &mut self,
        input: &EmulationInput,
        rig: &EmulatorRig,
        estimator: &mut Estimator,
        load: &mut dyn Load,
    ) -> EmulationOutput {
        let dt = rig.dt;
        let lim = rig.i_limit;
        let theta_m = input.count2 as f64 * rig.q;
        let jl = load.inertia();
        // Committed reference over the cycle that has just ended, with the measured current.
        let b = self.belief;
        let act = self.reference_actuator(rig);
        let iv = if self.started {
            self.reference
                .advance(&act, b.j1 + b.scale * jl, b.scale, load, input.i1, dt)
        } else {
            self.reference.theta = theta_m;
            self.reference.t = input.t;
            Interval::default()
        };
        self.reference.t = input.t;
        // Observer: the known torque with the friction the reference says the shaft had,
        // scaled to the inertia the observer was built with.
        let applied = b.kt1 * input.i1 + b.kt2 * self.last_i;
        let known = if self.started {
            (applied - (b.b1 + b.b2) * iv.omega - (b.tc1 + b.tc2) * iv.sigma) * rig.inertia()
                / b.inertia()
        } else {
            0.0
        };
        let est = estimator.update(&Measurement {
            t: input.t,
            theta: theta_m,
            edge_time: input.edge_time2,
            torque: known,
        });
        // Identification of the totals from the cycle that has just ended.
        if let Some(id) = self.identifier.as_mut() {
            if self.started {
                id.update(theta_m, applied, iv.sigma);
            }
            self.belief = id.belief();
        }
        let b = self.belief;
        // Predicted reference over the coming cycle, with the current held: the
        // feed-forward's torques.
        let act = self.reference_actuator(rig);
        let mut ahead = self.reference.clone();
        let pv = ahead.advance(&act, b.j1 + b.scale * jl, b.scale, load, input.i1, dt);
        let rest_speed = 10.0 * act.coulomb_speed;
        let at_rest = self.reference.omega.abs() < rest_speed
            && ahead.omega.abs() < rest_speed
            && pv.sigma.abs() < REST_SIGMA;
        let sigma = if at_rest {
            if !self.was_at_rest {
                self.rest_fraction = pv.sigma;
            }
            self.rest_fraction =
                self.rest_pole * self.rest_fraction + (1.0 - self.rest_pole) * pv.sigma;
            self.rest_fraction
        } else {
            pv.sigma
        };
        self.was_at_rest = at_rest;
        // The torque the cycle that has just ended needed (with the current it really had)
        // against the feed-forward it got: the difference is owed to the next cycle. At
        // rest nothing is owed (the shaft is held; the difference is current noise).
        if self.started && !at_rest {
            let needed = (b.j2 - b.scale * jl) * iv.alpha + b.b2 * iv.omega + b.tc2 * iv.sigma
                - iv.load_torque;
            self.debt += dt * (needed - b.kt2 * (self.last_i - self.last_i_fb));
            // What the current limit kept from being paid is not carried on for ever.
            let most = 2.0 * b.kt2 * lim * dt;
            self.debt = self.debt.clamp(-most, most);
        } else {
            self.debt = 0.0;
        }
        let i_ff = ((b.j2 - b.scale * jl) * pv.alpha + b.b2 * pv.omega + b.tc2 * sigma
            - pv.load_torque
            + self.debt / dt)
            / b.kt2;
        let wc = 2.0 * std::f64::consts::PI * self.bandwidth_hz;
        let kp = wc * b.inertia() / b.kt2;
        let w = self.reference.omega;
        let i_fb = self.pi(w - est.omega, i_ff, kp, kp * wc / 4.0, lim, dt);
        let out = EmulationOutput {
            i: (i_ff + i_fb).clamp(-lim, lim),
            estimate: est,
            torque_ref: jl * pv.alpha + pv.load_torque / b.scale,
            omega_ref: w,
            i_ff,
            i_fb,
        };
        self.started = true;
        self.last_i = out.i;
        self.last_i_fb = i_fb;
        self.last_omega = est.omega;
        out
    }
}
