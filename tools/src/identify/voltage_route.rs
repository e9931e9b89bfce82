//! The paper's route under voltage drive: the Bode plot of speed over terminal voltage is
//! a second-order system,
//!
//! `Ω/U = Kt / ((L s + R)(J s + B) + Kt Ke) = g ω_n² / (s² + 2ζ ω_n s + ω_n²)`,
//!
//! with `ω_n² = (R B + Kt Ke)/(L J)`, `2ζω_n = R/L + B/J` and the DC gain
//! `g = Kt/(R B + Kt Ke)`. The fit gives `g, ω_n, ζ` (and a delay); with R, L, Kt, Ke from
//! the rig file, the two real poles `p_m < p_e` of `s² + 2ζω_n s + ω_n²` (mechanical and
//! electrical; `ζ > 1` on this rig) give
//!
//! `J = Kt / (g p_m (R − L p_m + L B/J))`, `B = (Kt/g − Kt Ke)/R`,
//!
//! (from `p_m p_e = ω_n²` and `p_m + p_e = R/L + B/J`; the `L B/J` term is a 10⁻⁴
//! correction, taken by one iteration). This uses the slow pole and the DC gain, which the
//! Bode plot pins down, and the inductance only in the small `L p_m` term: the fast pole,
//! near the Nyquist frequency and shaped by delays, would carry its error straight into J
//! (`J = Kt/(L g p_m p_e)`). B is the small difference of two large numbers (on the
//! paper's rig `R·B` is under 2 % of `Kt·Ke`); its uncertainty, propagated from the fit's
//! covariance, says how little the Bode plot tells of it.

use rustfft::num_complex::Complex;
use serde::Serialize;

use super::estimate::{Value, median};
use super::frf::{FrfPoint, log_residuals, sampled};

/// Motor constants the route needs (from the rig file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotorConstants {
    /// Armature resistance, Ω.
    pub r: f64,
    /// Armature inductance, H (> 0).
    pub l: f64,
    /// Torque constant, N·m/A.
    pub kt: f64,
    /// Back-EMF constant, V·s/rad.
    pub ke: f64,
}

/// The result of the paper's route.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VoltageRoute {
    /// Natural frequency ω_n/2π, Hz.
    pub f_n_hz: Value,
    /// Damping ratio ζ.
    pub zeta: Value,
    /// DC gain g, rad/s per V.
    pub gain: Value,
    /// Inertia J, kg·m² (everything on the shaft).
    pub j: Value,
    /// Viscous friction B, N·m·s/rad.
    pub b: Value,
    /// Reduced χ² of the fit.
    pub chi2_red: f64,
    /// Points used.
    pub points: usize,
    /// Median coherence of the points used.
    pub median_coherence: f64,
}

/// The second-order model's measured-speed response (rad/s per V) at `f_hz`.
pub fn response(
    gain: f64,
    wn: f64,
    zeta: f64,
    tau: f64,
    f_hz: f64,
    dt: f64,
    shift: f64,
) -> Complex<f64> {
    let g = move |s: Complex<f64>| {
        (-s * tau).exp() * gain * wn * wn / (s * (s * s + s * (2.0 * zeta * wn) + wn * wn))
    };
    sampled(&g, f_hz, dt, shift)
}

/// J and B from the fitted gain, natural frequency and damping ratio.
fn j_b(g: f64, wn: f64, zeta: f64, m: &MotorConstants) -> (f64, f64) {
    let root = (zeta * zeta - 1.0).max(0.0).sqrt();
    let p_m = wn * (zeta - root);
    let b = (m.kt / g - m.kt * m.ke) / m.r;
    let j0 = m.kt / (g * p_m * (m.r - m.l * p_m));
    let j = m.kt / (g * p_m * (m.r - m.l * p_m + m.l * b / j0));
    (j, b)
}

/// Fits the second-order model to `points` (speed per volt, coherence ≥ `min_coherence`)
/// and derives J and B. `shift` is the voltage column's timing (a command: 0). `None` when
/// the fit fails or the motor constants give a non-physical J.
pub fn fit(
    points: &[FrfPoint],
    motor: &MotorConstants,
    dt: f64,
    shift: f64,
    min_coherence: f64,
) -> Option<VoltageRoute> {
    let used: Vec<&FrfPoint> = points
        .iter()
        .filter(|p| p.coherence >= min_coherence)
        .collect();
    if used.len() < 6 || motor.l <= 0.0 {
        return None;
    }
    // Start values from the motor constants and the lowest point's gain.
    let g0 = used[0].magnitude.max(1e-9);
    let wn0 = (motor.kt * motor.ke / (motor.l * 1e-5)).sqrt();
    let zeta0 = (motor.r / motor.l) / (2.0 * wn0);
    let residuals = |p: &[f64]| {
        let (g, wn, z, tau) = (p[0].exp(), p[1].exp(), p[2].exp(), p[3] * 1e-6);
        log_residuals(&used, |f| response(g, wn, z, tau, f, dt, shift))
    };
    let f = super::fit::levenberg_marquardt(residuals, &[g0.ln(), wn0.ln(), zeta0.ln(), 0.0], 300)?;
    let (g, wn, z) = (f.p[0].exp(), f.p[1].exp(), f.p[2].exp());
    let (j, b) = j_b(g, wn, z, motor);
    if !(j.is_finite() && j > 0.0) {
        return None;
    }
    // Propagate (ln g, ln ω_n, ln ζ) to (J, B) by finite differences.
    let h = 1e-6;
    let shifted = [
        j_b(g * (1.0 + h), wn, z, motor),
        j_b(g, wn * (1.0 + h), z, motor),
        j_b(g, wn, z * (1.0 + h), motor),
    ];
    let dj: Vec<f64> = shifted.iter().map(|s| (s.0 - j) / h).collect();
    let db: Vec<f64> = shifted.iter().map(|s| (s.1 - b) / h).collect();
    let var = |d: &[f64]| {
        let mut v = 0.0;
        for r in 0..3 {
            for c in 0..3 {
                v += d[r] * d[c] * f.cov[(r, c)];
            }
        }
        v
    };
    let sd = |i: usize| f.cov[(i, i)].max(0.0).sqrt();
    let coh: Vec<f64> = used.iter().map(|p| p.coherence).collect();
    Some(VoltageRoute {
        f_n_hz: Value::new(
            wn / (2.0 * std::f64::consts::PI),
            wn * sd(1) / (2.0 * std::f64::consts::PI),
        ),
        zeta: Value::new(z, z * sd(2)),
        gain: Value::new(g, g * sd(0)),
        j: Value::new(j, var(&dj).max(0.0).sqrt()),
        b: Value::new(b, var(&db).max(0.0).sqrt()),
        chi2_red: f.chi2 / f.dof.max(1) as f64,
        points: used.len(),
        median_coherence: median(&coh),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points of the exact voltage-drive response of a Pittman-like motor on 8e-6 kg·m²:
    /// the route gives J back within 0.5 % and B with a large uncertainty.
    #[test]
    fn paper_route_recovers_j_from_exact_points() {
        let m = MotorConstants {
            r: 3.97,
            l: 2.6e-3,
            kt: 0.0373,
            ke: 0.0373,
        };
        let (j, b, dt) = (8e-6, 6e-6, 1e-3);
        let g = move |s: Complex<f64>| m.kt / (s * ((s * m.l + m.r) * (s * j + b) + m.kt * m.ke));
        let mut rng = hil_models::random::Gaussian::new(2);
        let pts: Vec<FrfPoint> = [
            1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 30.0, 50.0, 80.0, 120.0, 200.0,
        ]
        .iter()
        .map(|&f| {
            let h = sampled(&g, f, dt, 0.0)
                * Complex::new(1.0 + 0.002 * rng.sample(), 0.002 * rng.sample());
            FrfPoint::new(f, h, 0.999, 0.002)
        })
        .collect();
        let r = fit(&pts, &m, dt, 0.0, 0.8).unwrap();
        assert!((r.j.value / j - 1.0).abs() < 0.005, "{r:?}");
        assert!((r.j.value - j).abs() < 4.0 * r.j.std, "{r:?}");
        // B is poorly observable: with 0.2 % scatter its σ is several % of its value.
        assert!(r.b.std > 0.03 * b, "{r:?}");
        assert!((r.b.value - b).abs() < 4.0 * r.b.std, "{r:?}");
    }
}
