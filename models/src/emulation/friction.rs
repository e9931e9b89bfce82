//! Stick–slip (Karnopp) friction observer for the Coulomb compensation of inverse dynamics.
//!
//! At a speed reversal a speed estimate changes sign a few samples late, so a compensation
//! `T_c2·sgn ω̂` pushes the wrong way exactly when the real rig is deciding whether to stick
//! (the actuator's static friction T_c1 holds it while the drive torque is below T_c1). The
//! emulated rig has T_c1 + T_c2 of static friction, so the load motor must reproduce the
//! real rig's stick and slip: while sliding it pushes T_c2 along the motion; at rest it
//! pushes `T_c2·drive/T_c1`, the same fraction of its friction as the actuator's static
//! friction is holding, so that the emulated shaft breaks away exactly when
//! |drive| > T_c1, as the real one does (|drive + T_c2·drive/T_c1| < T_c1 + T_c2 ⇔
//! |drive| < T_c1).

//!
//! At rest any σ ∈ [−1, 1] holds the emulated shaft while |drive| < T_c1
//! (|drive + T_c2·σ| ≤ |drive| + T_c2 < T_c1 + T_c2), so the fraction can be low-passed
//! there ([`StickSlip::with_rest_filter`]): unfiltered it copies the measured-current noise
//! onto the load current; the breakaway decision itself uses the unfiltered drive.

/// The stick/slip state and the Coulomb fraction σ ∈ [−1, 1] it gives.
#[derive(Debug, Clone)]
pub struct StickSlip {
    stuck: bool,
    sign: f64,
    /// Pole of the first-order low-pass on the fraction at rest (0: none).
    pole: f64,
    rest: f64,
}

impl Default for StickSlip {
    fn default() -> Self {
        StickSlip {
            stuck: true,
            sign: 0.0,
            pole: 0.0,
            rest: 0.0,
        }
    }
}

impl StickSlip {
    /// At rest, no filter on the fraction.
    pub fn new() -> Self {
        Self::default()
    }

    /// At rest, the fraction at rest low-passed at `cutoff_hz` (Hz) for a cycle of `dt` (s).
    pub fn with_rest_filter(cutoff_hz: f64, dt: f64) -> Self {
        StickSlip {
            pole: (-2.0 * std::f64::consts::PI * cutoff_hz * dt).exp(),
            ..Self::default()
        }
    }

    fn at_rest(&mut self, fraction: f64) -> f64 {
        self.rest = self.pole * self.rest + (1.0 - self.pole) * fraction;
        self.rest
    }

    /// True while the shaft is believed at rest.
    pub fn stuck(&self) -> bool {
        self.stuck
    }

    /// Updates the state for the coming cycle and returns σ. `omega_pred`: speed predicted
    /// for the coming cycle, rad/s; `omega_slip`: a speed beyond which the shaft is moving
    /// whatever the logic believed, rad/s (a few encoder counts per cycle); `drive`: the
    /// torque that would act on the *real* rig at rest apart from its friction
    /// (Kt₁·i₁ − T_L(t, θ, 0)), N·m; `holding`: the real rig's static friction T_c1, N·m.
    pub fn update(&mut self, omega_pred: f64, omega_slip: f64, drive: f64, holding: f64) -> f64 {
        let holding = holding.max(f64::MIN_POSITIVE);
        if self.stuck {
            if drive.abs() > holding {
                self.stuck = false;
                self.sign = drive.signum();
            } else if omega_pred.abs() > omega_slip {
                self.stuck = false;
                self.sign = omega_pred.signum();
            } else {
                return self.at_rest(drive / holding);
            }
            self.rest = self.sign;
            return self.sign;
        }
        let s = if omega_pred == 0.0 {
            self.sign
        } else {
            omega_pred.signum()
        };
        if s != self.sign {
            if drive.abs() <= holding {
                // Through zero with a drive the static friction holds: it sticks.
                self.stuck = true;
                self.rest = drive / holding;
                return self.rest;
            }
            if drive.signum() == s {
                // Driven through zero: it slides on the other way.
                self.sign = s;
            }
            // Otherwise the drive still pushes the way it slides: the estimate lags (just
            // after a breakaway), keep the sign.
        }
        self.rest = self.sign;
        self.sign
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sliding: σ follows the predicted speed's sign; a reversal with a drive below the
    /// holding torque sticks (σ = drive/T_c1); a drive beyond it breaks away.
    #[test]
    fn sticks_at_reversal_and_breaks_away() {
        let mut f = StickSlip::new();
        // At rest, small drive: the proportional fraction.
        assert_eq!(f.update(0.0, 3.0, 0.002, 0.004), 0.5);
        assert!(f.stuck());
        // Drive beyond the static friction: slides in its direction.
        assert_eq!(f.update(0.0, 3.0, 0.005, 0.004), 1.0);
        assert_eq!(f.update(10.0, 3.0, 0.005, 0.004), 1.0);
        // Decelerating through zero with a small drive: sticks.
        assert_eq!(f.update(-0.1, 3.0, -0.001, 0.004), -0.25);
        assert!(f.stuck());
        // Reversal with a large drive: slides on in the new direction.
        assert_eq!(f.update(0.0, 3.0, -0.006, 0.004), -1.0);
        assert_eq!(f.update(2.0, 3.0, 0.006, 0.004), 1.0);
        assert!(!f.stuck());
        // Just after a breakaway a lagging estimate of the other sign does not reverse it.
        let mut h = StickSlip::new();
        assert_eq!(h.update(-0.5, 3.0, 0.005, 0.004), 1.0);
        assert_eq!(h.update(-0.1, 3.0, 0.005, 0.004), 1.0);
        // Moving fast although believed stuck: slides.
        let mut g = StickSlip::new();
        assert_eq!(g.update(-5.0, 3.0, 0.0, 0.004), -1.0);
    }

    /// The low-pass at rest: a first-order step response toward the fraction, the
    /// breakaway unfiltered.
    #[test]
    fn fraction_at_rest_is_low_passed() {
        let mut f = StickSlip::with_rest_filter(20.0, 1e-3);
        let p = (-2.0 * std::f64::consts::PI * 20.0 * 1e-3f64).exp();
        let mut expect = 0.0;
        for _ in 0..50 {
            expect = p * expect + (1.0 - p) * 0.5;
            let s = f.update(0.0, 3.0, 0.002, 0.004);
            assert!((s - expect).abs() < 1e-12, "{s} vs {expect}");
        }
        assert_eq!(f.update(0.0, 3.0, -0.005, 0.004), -1.0);
    }
}
