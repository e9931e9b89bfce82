//! The paper's inverse dynamics: `i₂ = ((J₂ − J_L)·α̂ + B₂ω̂ + T_c2·σ − T_L(ω̂))/Kt₂`.

use super::friction::StickSlip;
use super::{CoulombSign, EmulationInput, EmulationOutput, EmulatorRig, smooth_sign};
use crate::estimate::{Estimator, Measurement};
use crate::load::Load;

/// Speed of the legacy observer friction model's tanh, rad/s.
const OBSERVER_COULOMB_SPEED: f64 = 0.5;

/// Cut-off of the low-pass on the Coulomb fraction at rest, Hz ([`StickSlip`]).
const REST_FRACTION_HZ: f64 = 20.0;

/// Inverse-dynamics state between cycles.
pub(super) struct InverseDynamics {
    compensate_coulomb: bool,
    coulomb_speed: f64,
    sign: CoulombSign,
    friction: StickSlip,
    last_i: f64,
    last_omega: f64,
    /// Coulomb fraction of the whole shaft's friction over the last cycle (stick–slip).
    last_sigma: f64,
}

impl InverseDynamics {
    pub(super) fn new(
        compensate_coulomb: bool,
        coulomb_speed: f64,
        sign: CoulombSign,
        dt: f64,
    ) -> Self {
        InverseDynamics {
            compensate_coulomb,
            coulomb_speed,
            sign,
            friction: StickSlip::with_rest_filter(REST_FRACTION_HZ, dt),
            last_i: 0.0,
            last_omega: 0.0,
            last_sigma: 0.0,
        }
    }

    /// Known torque on the rig over the last cycle for the observer: the motor torques
    /// minus the friction modelled at the last estimate, N·m. With the stick–slip observer
    /// the shaft's friction is the fraction it decided (at rest: all the applied torque).
    fn known_torque(&self, rig: &EmulatorRig, i1: f64) -> f64 {
        let (a, m) = (&rig.actuator, &rig.motor);
        let w = self.last_omega;
        let applied = a.kt * i1 + m.kt * self.last_i;
        match self.sign {
            CoulombSign::Smooth => {
                let s = smooth_sign(w, OBSERVER_COULOMB_SPEED);
                applied - (a.b + m.b) * w - (a.coulomb + m.coulomb) * s
            }
            CoulombSign::StickSlip => {
                if self.friction.stuck() {
                    0.0
                } else {
                    applied - (a.b + m.b) * w - (a.coulomb + m.coulomb) * self.last_sigma
                }
            }
        }
    }

    pub(super) fn step(
        &mut self,
        input: &EmulationInput,
        rig: &EmulatorRig,
        estimator: &mut Estimator,
        load: &mut dyn Load,
    ) -> EmulationOutput {
        let m = Measurement {
            t: input.t,
            theta: input.count2 as f64 * rig.q,
            edge_time: input.edge_time2,
            torque: self.known_torque(rig, input.i1),
        };
        let est = estimator.update(&m);
        let jl = load.inertia();
        let mot = &rig.motor;
        let lim = rig.i_limit;
        let t_load = load.torque(input.t, est.theta, est.omega);
        let mut own = mot.b * est.omega;
        let sigma = match self.sign {
            CoulombSign::Smooth => smooth_sign(est.omega, self.coulomb_speed),
            CoulombSign::StickSlip => {
                let drive = rig.actuator.kt * input.i1 - load.torque(input.t, est.theta, 0.0);
                let omega_pred = est.omega + 0.5 * est.alpha * rig.dt;
                // A shaft believed at rest that moves by more than two counts a cycle slides.
                let slip = 2.0 * rig.q / rig.dt;
                self.friction
                    .update(omega_pred, slip, drive, rig.actuator.coulomb)
            }
        };
        if self.compensate_coulomb {
            own += mot.coulomb * sigma;
        }
        // Believed at rest, the shaft neither turns nor accelerates, whatever the lagging
        // estimate says.
        let (alpha, t_load) = if self.sign == CoulombSign::StickSlip && self.friction.stuck() {
            own = mot.coulomb * sigma;
            (0.0, load.torque(input.t, est.theta, 0.0))
        } else {
            (est.alpha, t_load)
        };
        let i = ((mot.j - jl) * alpha + own - t_load) / mot.kt;
        let out = EmulationOutput {
            i: i.clamp(-lim, lim),
            estimate: est,
            torque_ref: jl * alpha + t_load,
            omega_ref: est.omega,
            i_ff: i,
            i_fb: 0.0,
        };
        self.last_i = out.i;
        self.last_omega = est.omega;
        self.last_sigma = if self.friction.stuck() {
            0.0
        } else {
            sigma.signum()
        };
        out
    }
}
