//! The current-drive high-frequency asymptote for the inertia: on a rigid shaft the plant
//! from current to angle is `Kt/(s(J s + B))`, which above `B/J` (a fraction of a hertz
//! here) is `Kt/(J s²)`. Each measured point then gives `J_k = Kt·|m_k| / |H_k|`, with `m_k`
//! the sampled response of a unit inertia (zero-order hold, timing and speed difference
//! included, [`super::frf::sampled`]); the magnitude is used because it is insensitive to a
//! small unmodelled delay; points whose phase is more than 20° from an inertia's are left
//! out (a resonance, or bins the excitation does not reach). The points are averaged in `ln J` with weights `1/σ_k²` from
//! their coherence; the uncertainty is the weighted mean's, scaled up by √χ²_red when the
//! points scatter more than their coherence says (model error).

use rustfft::num_complex::Complex;
use serde::Serialize;

use super::estimate::{Value, median};
use super::frf::{FrfPoint, sampled};

/// Largest phase difference (rad) between a point and a pure inertia for the point to be
/// used: 20°, several times the phase of B or of a delay of the current loop below 100 Hz,
/// far less than a resonance or an input that does not drive the shaft.
pub const MAX_PHASE_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// The inertia from the high-frequency asymptote.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Asymptote {
    /// Inertia of everything on the shaft, kg·m².
    pub j: Value,
    /// Band used, Hz.
    pub band_hz: (f64, f64),
    /// Points used.
    pub points: usize,
    /// Reduced χ² of the points about their mean (≈ 1 when they agree within coherence).
    pub chi2_red: f64,
    /// Median coherence of the points used.
    pub median_coherence: f64,
}

/// J from the points of `frf` in `band` (Hz) with coherence ≥ `min_coherence`; `kt` in
/// N·m/A, `dt` the sample period, `shift` the current timing shift. `None` with fewer than
/// 3 points.
pub fn hf_inertia(
    frf: &[FrfPoint],
    kt: f64,
    dt: f64,
    shift: f64,
    band: (f64, f64),
    min_coherence: f64,
) -> Option<Asymptote> {
    let unit = |s: Complex<f64>| Complex::new(1.0, 0.0) / (s * s);
    let used: Vec<(f64, f64, f64)> = frf
        .iter()
        .filter(|p| p.freq_hz >= band.0 && p.freq_hz <= band.1 && p.coherence >= min_coherence)
        .filter_map(|p| {
            let m = sampled(&unit, p.freq_hz, dt, shift);
            // Only points in the inertia's regime: phase within 20° of a pure inertia.
            ((p.h() / m).arg().abs() <= MAX_PHASE_RAD).then(|| {
                (
                    (kt * m.norm() / p.magnitude).ln(),
                    p.std_rel.max(1e-6),
                    p.coherence,
                )
            })
        })
        .collect();
    if used.len() < 3 {
        return None;
    }
    let wsum: f64 = used.iter().map(|u| 1.0 / (u.1 * u.1)).sum();
    let mean = used.iter().map(|u| u.0 / (u.1 * u.1)).sum::<f64>() / wsum;
    let chi2: f64 = used.iter().map(|u| ((u.0 - mean) / u.1).powi(2)).sum();
    let chi2_red = chi2 / (used.len() - 1) as f64;
    let sd = (1.0 / wsum).sqrt() * chi2_red.max(1.0).sqrt();
    let j = mean.exp();
    let coh: Vec<f64> = used.iter().map(|u| u.2).collect();
    Some(Asymptote {
        j: Value::new(j, j * sd),
        band_hz: band,
        points: used.len(),
        chi2_red,
        median_coherence: median(&coh),
    })
}

/// The rigid model's measured-speed response (rad/s per A) at `f_hz`: plant
/// `Kt e^{−sτ}/(s(J s + B))` as sampled (see [`super::frf::sampled`]).
pub fn rigid_response(
    j: f64,
    b: f64,
    kt: f64,
    tau: f64,
    f_hz: f64,
    dt: f64,
    shift: f64,
) -> Complex<f64> {
    let g = |s: Complex<f64>| (-s * tau).exp() * kt / (s * (s * j + b));
    sampled(&g, f_hz, dt, shift)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_rigid_points_give_j_back() {
        let (j, b, kt, dt) = (8e-6, 6e-6, 0.0373, 1e-3);
        for shift in [0.0, 1.0] {
            let pts: Vec<FrfPoint> = [10.0, 20.0, 50.0, 100.0, 200.0, 350.0]
                .iter()
                .map(|&f| {
                    FrfPoint::new(f, rigid_response(j, b, kt, 0.0, f, dt, shift), 0.999, 0.01)
                })
                .collect();
            let a = hf_inertia(&pts, kt, dt, shift, (10.0, 400.0), 0.8).unwrap();
            // B/(J ω) ≤ 0.012 at 10 Hz changes |H| by < 1e-4: J within 1e-4.
            assert!((a.j.value / j - 1.0).abs() < 1e-4, "{:?}", a.j);
            assert_eq!(a.points, 6);
            assert!(a.j.std / j < 0.01);
        }
    }
}
