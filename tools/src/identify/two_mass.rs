//! Two-mass fit for a flexible shaft: the actuator (J₁) and the far side (J₂) joined by a
//! spring K_s with damping c. From current to the actuator's angle,
//!
//! `Θ₁/I = Kt/(1 + sτ) · Z₂ / (Z₁ Z₂ − S²)`, `Z₁ = J₁s² + B s + S`, `Z₂ = J₂s² + S`, `S = c s + K_s`,
//!
//! with an antiresonance at `ω_a = √(K_s/J₂)` (the far side swings against the spring and
//! the actuator stands almost still) and a resonance at `ω_r = √(K_s (J₁+J₂)/(J₁J₂))`.
//!
//! **Detection**: the ratio of the measured response to the rigid one of the total inertia
//! dips below ½ and then rises above 2 at a higher frequency. **Start values**: `J₂ =
//! J (ω_a/ω_r)²`, `J₁ = J − J₂`, `K_s = J₂ ω_a²`. **Fit**: Levenberg–Marquardt on
//! `ln J₁, ln J₂, ln K_s, ln c` and the current loop's time constant τ, minimising
//! `|ln(H_k / H_model,k)|² / σ_k²` over the points (log magnitude and phase, each with the
//! point's relative σ from its coherence), the model sampled as the record was
//! ([`super::frf::sampled`]). B is held at the value from friction (it barely shapes the
//! response above a few hertz). The covariance is the fit's, scaled by the reduced χ².

use std::f64::consts::PI;

use rustfft::num_complex::Complex;
use serde::Serialize;

use super::asymptote::rigid_response;
use super::estimate::{Value, median};
use super::frf::{FrfPoint, log_residuals, sampled};

/// A two-mass fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TwoMass {
    /// Actuator-side inertia J₁, kg·m².
    pub j1: Value,
    /// Far-side inertia J₂, kg·m².
    pub j2: Value,
    /// Total inertia J₁ + J₂, kg·m² (with the covariance of the two).
    pub j_total: Value,
    /// Shaft stiffness K_s, N·m/rad.
    pub ks: Value,
    /// Shaft damping c, N·m·s/rad.
    pub damping: Value,
    /// Time constant of the torque behind the measured current (current loop), s.
    pub lag: Value,
    /// Antiresonance √(K_s/J₂)/2π, Hz.
    pub f_anti_hz: f64,
    /// Resonance √(K_s(J₁+J₂)/(J₁J₂))/2π, Hz.
    pub f_res_hz: f64,
    /// Reduced χ² of the fit.
    pub chi2_red: f64,
    /// Points used.
    pub points: usize,
    /// Median coherence of the points used.
    pub median_coherence: f64,
}

/// Parameters of the two-mass model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoMassModel {
    /// J₁, kg·m².
    pub j1: f64,
    /// J₂, kg·m².
    pub j2: f64,
    /// K_s, N·m/rad.
    pub ks: f64,
    /// c, N·m·s/rad.
    pub c: f64,
    /// B on the actuator, N·m·s/rad.
    pub b: f64,
    /// Time constant of the torque's first-order lag behind the current, s.
    pub tau: f64,
}

impl TwoMassModel {
    /// Measured-speed response (rad/s per A) at `f_hz` as sampled every `dt` with timing
    /// shift `shift`.
    pub fn response(&self, kt: f64, f_hz: f64, dt: f64, shift: f64) -> Complex<f64> {
        let m = *self;
        let g = move |s: Complex<f64>| {
            let sp = s * m.c + m.ks;
            let z1 = s * s * m.j1 + s * m.b + sp;
            let z2 = s * s * m.j2 + sp;
            kt / (s * m.tau + 1.0) * z2 / (z1 * z2 - sp * sp)
        };
        sampled(&g, f_hz, dt, shift)
    }
}

/// Antiresonance and resonance frequencies (Hz) if the points show a flexible shaft: the
/// ratio to the rigid response of `j_total` dips below ½ and later exceeds 2 (points with
/// coherence ≥ 0.3; the resonance itself, where the actuator moves most, must have
/// coherence ≥ `min_coherence`, so that noise is not taken for a mode).
pub fn detect(
    points: &[FrfPoint],
    j_total: f64,
    b: f64,
    kt: f64,
    dt: f64,
    shift: f64,
    min_coherence: f64,
) -> Option<(f64, f64)> {
    let ratio: Vec<(f64, f64, f64)> = points
        .iter()
        .filter(|p| p.coherence >= 0.3)
        .map(|p| {
            let r = rigid_response(j_total, b, kt, 0.0, p.freq_hz, dt, shift).norm();
            (p.freq_hz, p.magnitude / r, p.coherence)
        })
        .collect();
    let (ir, &(f_r, peak, coh)) = ratio
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.1.total_cmp(&b.1.1))?;
    if peak < 2.0 || coh < min_coherence {
        return None;
    }
    let &(f_a, dip, _) = ratio[..ir].iter().min_by(|a, b| a.1.total_cmp(&b.1))?;
    (dip <= 0.5).then_some((f_a, f_r))
}

/// Fits the two-mass model to `points` (coherence ≥ `min_coherence`, frequency ≥
/// `f_min`), starting from the total inertia and the detected frequencies. `None` when the
/// fit fails or gives non-physical values.
#[allow(clippy::too_many_arguments)]
pub fn fit(
    points: &[FrfPoint],
    kt: f64,
    b: f64,
    dt: f64,
    shift: f64,
    j_total: f64,
    (f_a, f_r): (f64, f64),
    min_coherence: f64,
    f_min: f64,
) -> Option<TwoMass> {
    let used: Vec<&FrfPoint> = points
        .iter()
        .filter(|p| p.coherence >= min_coherence && p.freq_hz >= f_min)
        .collect();
    if used.len() < 8 {
        return None;
    }
    let ratio = (f_a / f_r).powi(2);
    let j2 = j_total * ratio;
    let j1 = j_total - j2;
    let ks = j2 * (2.0 * PI * f_a).powi(2);
    let c = 2.0 * 0.02 * ks / (2.0 * PI * f_a);
    let model = |p: &[f64]| TwoMassModel {
        j1: p[0].exp(),
        j2: p[1].exp(),
        ks: p[2].exp(),
        c: p[3].exp(),
        b,
        tau: p[4] * 1e-6,
    };
    let residuals = |p: &[f64]| {
        let m = model(p);
        log_residuals(&used, |f| m.response(kt, f, dt, shift))
    };
    let p0 = [j1.ln(), j2.ln(), ks.ln(), c.ln(), 0.0];
    let f = super::fit::levenberg_marquardt(residuals, &p0, 200)?;
    let m = model(&f.p);
    if !(m.j1 > 0.0 && m.j2 > 0.0 && m.ks > 0.0) || m.j1 > 10.0 * j_total || m.j2 > 10.0 * j_total {
        return None;
    }
    let sd = |i: usize| f.cov[(i, i)].max(0.0).sqrt();
    // ln-parameters: σ(x) = x·σ(ln x); J₁ + J₂ from the joint covariance.
    let var_total = m.j1 * m.j1 * f.cov[(0, 0)]
        + m.j2 * m.j2 * f.cov[(1, 1)]
        + 2.0 * m.j1 * m.j2 * f.cov[(0, 1)];
    let coh: Vec<f64> = used.iter().map(|p| p.coherence).collect();
    Some(TwoMass {
        j1: Value::new(m.j1, m.j1 * sd(0)),
        j2: Value::new(m.j2, m.j2 * sd(1)),
        j_total: Value::new(m.j1 + m.j2, var_total.max(0.0).sqrt()),
        ks: Value::new(m.ks, m.ks * sd(2)),
        damping: Value::new(m.c, m.c * sd(3)),
        lag: Value::new(m.tau, sd(4) * 1e-6),
        f_anti_hz: (m.ks / m.j2).sqrt() / (2.0 * PI),
        f_res_hz: (m.ks * (m.j1 + m.j2) / (m.j1 * m.j2)).sqrt() / (2.0 * PI),
        chi2_red: f.chi2 / f.dof.max(1) as f64,
        points: used.len(),
        median_coherence: median(&coh),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact model points with 1 % scatter: detection finds both frequencies near the
    /// closed forms and the fit returns J₁, J₂, K_s within 1 %.
    #[test]
    fn detects_and_fits_a_flexible_shaft() {
        let (kt, dt, b) = (0.0373, 1e-3, 6e-6);
        let truth = TwoMassModel {
            j1: 3.2e-6,
            j2: 5e-6,
            ks: 2.0,
            c: 1e-4,
            b,
            tau: 80e-6,
        };
        let fa = (truth.ks / truth.j2).sqrt() / (2.0 * PI);
        let fr = (truth.ks * (truth.j1 + truth.j2) / (truth.j1 * truth.j2)).sqrt() / (2.0 * PI);
        let mut g = hil_models::random::Gaussian::new(8);
        let pts: Vec<FrfPoint> = (4..=400)
            .step_by(2)
            .map(|f| {
                let f = f as f64;
                let h = truth.response(kt, f, dt, 1.0)
                    * Complex::new(1.0 + 0.01 * g.sample(), 0.01 * g.sample());
                FrfPoint::new(f, h, 0.99, 0.01)
            })
            .collect();
        let (da, dr) = detect(&pts, truth.j1 + truth.j2, b, kt, dt, 1.0, 0.8).unwrap();
        assert!(
            (da - fa).abs() < 4.0 && (dr - fr).abs() < 4.0,
            "{da} {dr} vs {fa} {fr}"
        );
        let f = fit(
            &pts,
            kt,
            b,
            dt,
            1.0,
            truth.j1 + truth.j2,
            (da, dr),
            0.5,
            2.0,
        )
        .unwrap();
        for (v, t) in [(f.j1, truth.j1), (f.j2, truth.j2), (f.ks, truth.ks)] {
            assert!((v.value / t - 1.0).abs() < 0.01, "{v:?} vs {t}");
            assert!((v.value - t).abs() < 4.0 * v.std, "{v:?} vs {t}");
        }
        assert!((f.lag.value - 80e-6).abs() < 20e-6, "{:?}", f.lag);
        // A rigid response is not taken for a flexible shaft.
        let rigid: Vec<FrfPoint> = (4..=400)
            .step_by(2)
            .map(|f| {
                FrfPoint::new(
                    f as f64,
                    rigid_response(8.2e-6, b, kt, 0.0, f as f64, dt, 1.0),
                    0.99,
                    0.01,
                )
            })
            .collect();
        assert_eq!(detect(&rigid, 8.2e-6, b, kt, dt, 1.0, 0.8), None);
    }
}
