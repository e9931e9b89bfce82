//! Time-domain least squares: `J·α + B·ω + T_c·sgn ω + T₀ = Kt·i` over the whole record.
//!
//! Speed and acceleration come from the angle by the zero-phase smoother at the fit's band
//! `f_b` ([`super::smoother`]); the aligned current ([`super::timing`]) and `sgn ω` pass
//! through the same zero-phase filter, so the filtered equation holds exactly (the filter
//! is linear) and only the band `< f_b` is fitted. Rows are dropped within `2/f_b` of either
//! end (filter start-up), where `|ω|` is below the minimum speed, and within `1.5/f_b` of a
//! speed reversal (where the smoothed sign and stiction make the model wrong). With
//! `compliance` a fifth regressor `d⁴θ/dt⁴` takes the first correction of a flexible shaft
//! below its antiresonance: `T ≈ (J₁ + J₂)·α − (J₂²/K_s)·α̈`.
//!
//! **Uncertainty**: a moving-block bootstrap — the valid rows are cut into blocks of
//! `4/f_b` s (longer than the residuals' correlation), 400 resamples of blocks with
//! replacement are refitted (from per-block normal equations, so each costs a 5×5 solve),
//! and the standard deviation of the resampled parameters is the uncertainty. It holds
//! for coloured residuals, where `σ²(XᵀX)⁻¹` would be far too optimistic.

use serde::Serialize;

use super::estimate::{Value, mean_std};
use super::fit::{Normal, solve};
use super::smoother::{edge_samples, kinematics, zero_phase_lowpass};

/// Options of the time-domain fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeFitOptions {
    /// Band of the fit (cut-off of the smoother and of the equation filter), Hz.
    pub band_hz: f64,
    /// Rows with |ω| below this are dropped, rad/s.
    pub min_speed: f64,
    /// Add the compliance regressor d⁴θ/dt⁴.
    pub compliance: bool,
    /// Bootstrap resamples.
    pub resamples: usize,
}

/// The result of the time-domain fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimeFit {
    /// Inertia J, kg·m².
    pub j: Value,
    /// Viscous friction B, N·m·s/rad.
    pub b: Value,
    /// Coulomb friction T_c, N·m.
    pub coulomb: Value,
    /// Constant torque T₀, N·m (none when the speed never changes sign: then it is part
    /// of T_c).
    pub offset: Option<Value>,
    /// Coefficient of d⁴θ/dt⁴, N·m·s⁴/rad (−J₂²/K_s), with `compliance`.
    pub compliance: Option<Value>,
    /// RMS residual over RMS torque of the rows used.
    pub residual_ratio: f64,
    /// Rows used.
    pub rows: usize,
    /// Band of the fit, Hz.
    pub band_hz: f64,
    /// Bootstrap block length, s.
    pub block_s: f64,
    /// Reciprocal condition number of the scaled normal equations.
    pub rcond: f64,
}

/// Why the fit could not be made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TimeFitError {
    /// Too few usable rows (the shaft hardly turned above the minimum speed).
    TooFewRows(usize),
    /// The regressors are collinear: the record does not excite J, or B and T_c cannot be
    /// told apart.
    NotExcited,
}

/// Fits the record: raw angle `theta` (rad), `current` aligned with the acceleration (A),
/// `kt` (N·m/A), period `dt` (s); `exclude` marks rows not to use (none if empty).
pub fn fit(
    theta: &[f64],
    current: &[f64],
    kt: f64,
    dt: f64,
    exclude: &[bool],
    o: &TimeFitOptions,
) -> Result<TimeFit, TimeFitError> {
    let n = theta.len().min(current.len());
    let kin = kinematics(&theta[..n], dt, o.band_hz);
    let y: Vec<f64> = zero_phase_lowpass(&current[..n], o.band_hz, dt)
        .iter()
        .map(|i| kt * i)
        .collect();
    let sign: Vec<f64> = kin.omega.iter().map(|w| w.signum()).collect();
    let sgn = zero_phase_lowpass(&sign, o.band_hz, dt);
    let jerk2: Vec<f64> = if o.compliance {
        let a = &kin.alpha;
        (0..n)
            .map(|k| {
                if k == 0 || k + 1 >= n {
                    0.0
                } else {
                    (a[k + 1] - 2.0 * a[k] + a[k - 1]) / (dt * dt)
                }
            })
            .collect()
    } else {
        Vec::new()
    };
    // Rows near a reversal.
    let guard = ((1.5 / (o.band_hz * dt)).ceil() as usize).max(1);
    let mut near_rev = vec![false; n];
    for k in 1..n {
        if sign[k] != sign[k - 1] {
            for v in &mut near_rev[k.saturating_sub(guard)..(k + guard).min(n)] {
                *v = true;
            }
        }
    }
    let edge = edge_samples(o.band_hz, dt);
    let valid: Vec<usize> = (edge..n.saturating_sub(edge))
        .filter(|&k| {
            kin.omega[k].abs() >= o.min_speed
                && !near_rev[k]
                && !exclude.get(k).copied().unwrap_or(false)
        })
        .collect();
    if valid.len() < 200 {
        return Err(TimeFitError::TooFewRows(valid.len()));
    }
    let both = valid.iter().any(|&k| sign[k] > 0.0) && valid.iter().any(|&k| sign[k] < 0.0);
    let row = |k: usize| -> Vec<f64> {
        let mut x = vec![kin.alpha[k], kin.omega[k], sgn[k]];
        if both {
            x.push(1.0);
        }
        if o.compliance {
            x.push(jerk2[k]);
        }
        x
    };
    let np = 3 + usize::from(both) + usize::from(o.compliance);
    let block = ((4.0 / (o.band_hz * dt)).ceil() as usize).max(20);
    let mut blocks: Vec<Normal> = Vec::new();
    let mut total = Normal::new(np);
    for chunk in valid.chunks(block) {
        let mut b = Normal::new(np);
        for &k in chunk {
            b.add(&row(k), y[k]);
        }
        total.merge(&b);
        blocks.push(b);
    }
    let sol = solve(&total, 1e-9).ok_or(TimeFitError::NotExcited)?;
    // Moving-block bootstrap.
    let mut rng = hil_models::random::Gaussian::new(0x1D3);
    let mut draws: Vec<Vec<f64>> = vec![Vec::new(); np];
    let nb = blocks.len();
    for _ in 0..o.resamples {
        let mut acc = Normal::new(np);
        for _ in 0..nb {
            let pick = ((rng.uniform() * nb as f64) as usize).min(nb - 1);
            acc.merge(&blocks[pick]);
        }
        if let Some(s) = solve(&acc, 1e-12) {
            for (d, v) in draws.iter_mut().zip(&s.p) {
                d.push(*v);
            }
        }
    }
    let sd = |i: usize| -> f64 {
        let (_, s) = mean_std(&draws[i]);
        if s.is_finite() { s } else { f64::INFINITY }
    };
    let yrms = (total.yy / total.rows as f64).sqrt();
    let mut idx = 3;
    let offset = both.then(|| {
        let v = Value::new(sol.p[idx], sd(idx));
        idx += 1;
        v
    });
    let compliance = o.compliance.then(|| Value::new(sol.p[idx], sd(idx)));
    Ok(TimeFit {
        j: Value::new(sol.p[0], sd(0)),
        b: Value::new(sol.p[1], sd(1)),
        coulomb: Value::new(sol.p[2], sd(2)),
        offset,
        compliance,
        residual_ratio: (sol.rss / total.rows as f64).sqrt() / yrms.max(1e-300),
        rows: total.rows,
        band_hz: o.band_hz,
        block_s: block as f64 * dt,
        rcond: sol.rcond,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::timing::CurrentTiming;
    use std::f64::consts::PI;

    /// A rigid inertia with viscous and Coulomb friction under a held current (exact
    /// integration between samples), quantised angle, 10 mA current noise: the fit returns
    /// J within 1 %, B and T_c within 5 %, and the bootstrap σ covers the error.
    #[test]
    fn recovers_a_rigid_load_from_a_quantised_angle() {
        let (j, b, tc, kt, dt) = (8e-6, 5e-6, 6e-3, 0.0373, 1e-3);
        let q = 2.0 * PI / 2000.0;
        let n = 20_000;
        let mut g = hil_models::random::Gaussian::new(5);
        // A mean current that drives the shaft both ways (slow square wave) plus a
        // multisine; substeps integrate ω' = (Kt i − B ω − T_c sgn ω)/J.
        let (mut th, mut w) = (0.0f64, 0.0f64);
        let (mut theta, mut meas) = (Vec::new(), Vec::new());
        let mut held = 0.0;
        for k in 0..n {
            let t = k as f64 * dt;
            theta.push((th / q).floor() * q);
            meas.push(held + 0.01 * g.sample());
            let slow = if (t / 4.0).fract() < 0.5 { 0.3 } else { -0.3 };
            let i = slow
                + [3.0, 7.0, 13.0, 29.0]
                    .iter()
                    .map(|f| 0.1 * (2.0 * PI * f * t).sin())
                    .sum::<f64>();
            for _ in 0..20 {
                let h = dt / 20.0;
                let a = (kt * i - b * w - tc * (w / 0.01).tanh()) / j;
                th += w * h + 0.5 * a * h * h;
                w += a * h;
            }
            held = i;
        }
        let cur = CurrentTiming::Measured.align(&meas);
        let o = TimeFitOptions {
            band_hz: 40.0,
            min_speed: 2.0,
            compliance: false,
            resamples: 200,
        };
        let f = fit(&theta, &cur, kt, dt, &[], &o).unwrap();
        assert!((f.j.value / j - 1.0).abs() < 0.01, "{f:?}");
        assert!((f.b.value / b - 1.0).abs() < 0.05, "{f:?}");
        assert!((f.coulomb.value / tc - 1.0).abs() < 0.05, "{f:?}");
        for (v, truth) in [(f.j, j), (f.b, b), (f.coulomb, tc)] {
            assert!(
                (v.value - truth).abs() < 4.0 * v.std + 0.002 * truth,
                "{v:?} vs {truth}"
            );
        }
        assert!(f.residual_ratio < 0.1, "{f:?}");
        // Nothing moves: the fit refuses.
        let still = vec![0.0; n];
        assert_eq!(
            fit(&still, &cur, kt, dt, &[], &o),
            Err(TimeFitError::TooFewRows(0))
        );
    }
}
