//! What the emulated rig reveals of itself, identified online while it emulates.
//!
//! The load model sees the encoders, the measured actuator current and its own command.
//! On the (rigid at these frequencies) shaft they give one equation,
//! `J α = Kt₁ i₁ + Kt₂ i₂ − B ω − T_c σ` with the *totals* J = J₁ + J₂, B = B₁ + B₂,
//! T_c = T_c1 + T_c2. In the emulator's torque scale (its rig file's Kt₁, Kt₂) the totals are
//! identifiable; three things are not, by any law: how each total splits between the two
//! motors (both sit on one shaft at one speed: one count of shaft twist is ≈ 1.3 N·m), the
//! absolute torque scale (every torque-like parameter ×c gives the same motion), and, in
//! closed loop, the ratio Kt₂/Kt₁ (the load current is itself a function of the motion).
//! [`RigIdentifier`] therefore identifies the three totals, keeps the rig file's split and
//! Kt ratio, and estimates the torque scale from how far the identified totals are from the
//! rig file's (weighted by the typical datasheet spread of each: ±10 % on J, ±20 % on
//! Coulomb friction, and the spread given for Kt — ±10 % from a datasheet, a couple of
//! percent when Kt = Ke was measured from the back-EMF). Errors common to both motors' parameters then cancel; the
//! differences between the two motors' errors remain.
//!
//! Regression: for a rigid body under a torque n_m held over each cycle, exactly,
//! `J·(θ_m − 2θ_{m−1} + θ_{m−2})/T² = (n_m + n_{m−1})/2`. Both sides (with the friction
//! regressors averaged the same way) pass through the same critically damped second-order
//! low-pass, then a recursive least-squares update whose prior is the rig file's totals.
//! Samples are used only while the reference has been sliding (|σ| ≥ 0.99) for three time
//! constants of that filter, since at rest the friction is a reaction, not ±T_c.

use super::EmulatorRig;

/// What a law believes of the rig, in the emulator's torque scale (the rig file's Kt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigBelief {
    /// Actuator inertia, kg·m².
    pub j1: f64,
    /// Actuator viscous friction, N·m·s/rad.
    pub b1: f64,
    /// Actuator Coulomb friction, N·m.
    pub tc1: f64,
    /// Actuator torque constant, N·m/A.
    pub kt1: f64,
    /// Load-motor inertia, kg·m².
    pub j2: f64,
    /// Load-motor viscous friction, N·m·s/rad.
    pub b2: f64,
    /// Load-motor Coulomb friction, N·m.
    pub tc2: f64,
    /// Load-motor torque constant, N·m/A.
    pub kt2: f64,
    /// Estimated ratio of the emulator's torque scale to the true one (1: the rig file's Kt
    /// are right); torques of the virtual load are multiplied by it.
    pub scale: f64,
}

impl RigBelief {
    /// The rig file's values, scale 1.
    pub fn from_rig(rig: &EmulatorRig) -> Self {
        let (a, m) = (&rig.actuator, &rig.motor);
        RigBelief {
            j1: a.j,
            b1: a.b,
            tc1: a.coulomb,
            kt1: a.kt,
            j2: m.j,
            b2: m.b,
            tc2: m.coulomb,
            kt2: m.kt,
            scale: 1.0,
        }
    }

    /// Total inertia J₁ + J₂, kg·m².
    pub fn inertia(&self) -> f64 {
        self.j1 + self.j2
    }
}

/// Critically damped second-order low-pass (two equal first-order sections).
#[derive(Debug, Clone, Copy)]
struct Lowpass2 {
    p: f64,
    s1: f64,
    s2: f64,
}

impl Lowpass2 {
    fn new(f_hz: f64, dt: f64) -> Self {
        Lowpass2 {
            p: (-2.0 * std::f64::consts::PI * f_hz * dt).exp(),
            s1: 0.0,
            s2: 0.0,
        }
    }
    fn update(&mut self, x: f64) -> f64 {
        self.s1 += (1.0 - self.p) * (x - self.s1);
        self.s2 += (1.0 - self.p) * (self.s1 - self.s2);
        self.s2
    }
}

/// Relative spread of the rig file's inertia, viscous and Coulomb friction assumed by the
/// identification's prior and its torque-scale estimate (datasheet values).
const SPREAD: [f64; 3] = [0.1, 0.1, 0.2];

/// Online identification of the emulated rig's totals (module doc).
#[derive(Debug, Clone)]
pub struct RigIdentifier {
    prior: RigBelief,
    /// Relative spread of the rig file's torque constants.
    kt_spread: f64,
    dt: f64,
    /// Estimated totals (J, B, T_c) in the emulator's torque scale.
    theta: [f64; 3],
    p: [[f64; 3]; 3],
    noise_var: f64,
    filters: [Lowpass2; 4],
    /// θ_{m−1}, θ_{m−2} (rad); torque, speed and Coulomb fraction of the last cycle.
    angles: [f64; 2],
    last: Option<(f64, f64, f64)>,
    samples: usize,
    sliding: usize,
    need: usize,
    updates: usize,
}

impl RigIdentifier {
    /// Starts from the rig file's values; `filter_hz`: the regression low-pass, Hz;
    /// `kt_spread`: how well the rig file's torque constants are known, relative (0.1 for a
    /// datasheet's, ≈ 0.02 for Kt = Ke measured from the back-EMF).
    pub fn new(rig: &EmulatorRig, filter_hz: f64, kt_spread: f64) -> Self {
        let prior = RigBelief::from_rig(rig);
        let theta = [
            prior.j1 + prior.j2,
            prior.b1 + prior.b2,
            prior.tc1 + prior.tc2,
        ];
        let mut p = [[0.0; 3]; 3];
        for i in 0..3 {
            // Prior spread of the totals in the emulator's scale: the parameter's own and
            // the torque constant's.
            let s = (SPREAD[i].powi(2) + kt_spread.powi(2)).sqrt() * theta[i];
            p[i][i] = s * s;
        }
        // Equation noise: the measured-current noise (≈10 mA on Kt₁) and one count of
        // quantisation in the filtered second difference, inflated by the correlation
        // length of the filter.
        let corr = 1.0 / (2.0 * std::f64::consts::PI * filter_hz * rig.dt);
        let e = 4e-4;
        RigIdentifier {
            prior,
            kt_spread: kt_spread.max(1e-6),
            dt: rig.dt,
            theta,
            p,
            noise_var: e * e * corr,
            filters: [Lowpass2::new(filter_hz, rig.dt); 4],
            angles: [0.0; 2],
            last: None,
            samples: 0,
            sliding: 0,
            need: (3.0 * corr).ceil() as usize,
            updates: 0,
        }
    }

    /// Feeds cycle m: `theta` the emulator motor's measured angle at t_m (rad); `torque` the
    /// motor torque over [t_{m−1}, t_m) in the emulator's scale, Kt₁·i₁ + Kt₂·i₂ (N·m);
    /// `sigma` the Coulomb fraction of the reference over that cycle.
    pub fn update(&mut self, theta: f64, torque: f64, sigma: f64) {
        self.samples += 1;
        let omega = if self.samples > 1 {
            (theta - self.angles[0]) / self.dt
        } else {
            0.0
        };
        let prev = self.last.replace((torque, omega, sigma));
        let ready = self.samples >= 3;
        let (a0, a1) = (self.angles[0], self.angles[1]);
        self.angles = [theta, a0];
        let Some((u0, w0, s0)) = prev else {
            return;
        };
        if !ready {
            return;
        }
        let y = 0.5 * (torque + u0);
        let x = [
            (theta - 2.0 * a0 + a1) / (self.dt * self.dt),
            0.5 * (omega + w0),
            0.5 * (sigma + s0),
        ];
        let yf = self.filters[0].update(y);
        let xf = [
            self.filters[1].update(x[0]),
            self.filters[2].update(x[1]),
            self.filters[3].update(x[2]),
        ];
        if sigma.abs() >= 0.99 && sigma.signum() == s0.signum() {
            self.sliding += 1;
        } else {
            self.sliding = 0;
        }
        if self.sliding < self.need || self.samples < 3 * self.need {
            return;
        }
        // Recursive least squares, scalar measurement.
        let dot = |a: &[f64; 3], b: &[f64; 3]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let px = self.p.map(|row| dot(&row, &xf));
        let s = self.noise_var + dot(&xf, &px);
        let err = yf - dot(&xf, &self.theta);
        let prior = [
            self.prior.j1 + self.prior.j2,
            self.prior.b1 + self.prior.b2,
            self.prior.tc1 + self.prior.tc2,
        ];
        for ((theta, row), (pi, t0)) in self
            .theta
            .iter_mut()
            .zip(self.p.iter_mut())
            .zip(px.iter().zip(prior))
        {
            *theta += pi / s * err;
            for (pij, pj) in row.iter_mut().zip(&px) {
                *pij -= pi * pj / s;
            }
            // Keep the totals physical whatever a burst of bad data did.
            *theta = theta.clamp(0.5 * t0, 2.0 * t0);
        }
        self.updates += 1;
    }

    /// Number of regression updates so far.
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// The identified totals (J, B, T_c) in the emulator's torque scale.
    pub fn totals(&self) -> [f64; 3] {
        self.theta
    }

    /// The belief: the identified totals split as the rig file splits them, the rig file's
    /// torque constants, and the torque scale estimated from the inertia and Coulomb
    /// totals against the rig file's (each weighted by 1/spread², with the torque
    /// constants' own prior of no error).
    pub fn belief(&self) -> RigBelief {
        let p = &self.prior;
        let split = |a: f64, b: f64, total: f64| {
            let s = if a + b > 0.0 { a / (a + b) } else { 0.5 };
            (s * total, (1.0 - s) * total)
        };
        let (j1, j2) = split(p.j1, p.j2, self.theta[0]);
        let (b1, b2) = split(p.b1, p.b2, self.theta[1]);
        let (tc1, tc2) = split(p.tc1, p.tc2, self.theta[2]);
        let w = SPREAD.map(|s| 1.0 / (s * s));
        let w_kt = 1.0 / (self.kt_spread * self.kt_spread);
        let ln_j = (self.theta[0] / (p.j1 + p.j2)).ln();
        let ln_c = if p.tc1 + p.tc2 > 0.0 {
            (self.theta[2] / (p.tc1 + p.tc2)).ln()
        } else {
            0.0
        };
        let scale = ((w[0] * ln_j + w[2] * ln_c) / (w[0] + w[2] + w_kt)).exp();
        RigBelief {
            j1,
            b1,
            tc1,
            kt1: p.kt1,
            j2,
            b2,
            tc2,
            kt2: p.kt2,
            scale,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> EmulatorRig {
        EmulatorRig::pittman_pair()
    }

    /// A rigid shaft with totals 15 % above the rig file's inertia, 25 % above its Coulomb
    /// friction, driven by a sliding multi-tone torque and read through a 2000-count
    /// encoder: the identified inertia and Coulomb totals come within 2 % of the truth.
    #[test]
    fn identifies_the_totals_of_a_quantised_rigid_shaft() {
        let r = rig();
        let mut id = RigIdentifier::new(&r, 20.0, 0.1);
        let (j, b, tc) = (1.15 * 6.4e-6, 4.6e-6, 1.25 * 8.4e-3);
        let (dt, q) = (r.dt, r.q);
        let (mut th, mut w) = (0.0f64, 50.0f64);
        for k in 0..6000 {
            let t = k as f64 * dt;
            // Torque keeping the shaft sliding forward (speed 20..110 rad/s).
            let u = tc
                + b * 60.0
                + 4e-3 * (2.0 * std::f64::consts::PI * 3.0 * t).sin()
                + 2e-3 * (2.0 * std::f64::consts::PI * 11.0 * t).sin();
            // Exact rigid-body step with the torque held (friction at the current speed).
            let n = u - b * w - tc;
            th += w * dt + 0.5 * n / j * dt * dt;
            w += n / j * dt;
            assert!(w > 5.0, "the test torque must keep the shaft sliding");
            id.update((th / q).floor() * q, u, 1.0);
        }
        let [jh, _, ch] = id.totals();
        assert!((jh / j - 1.0).abs() < 0.02, "J {jh:e} vs {j:e}");
        assert!((ch / tc - 1.0).abs() < 0.02, "Tc {ch:e} vs {tc:e}");
        let belief = id.belief();
        // The split follows the rig file (equal motors): half each.
        assert!((belief.j1 - 0.5 * jh).abs() < 1e-15);
        assert!(belief.scale > 1.0, "scale {}", belief.scale);
    }
}
