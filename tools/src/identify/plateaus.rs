//! Viscous and Coulomb friction from the steady currents of constant-speed plateaus: on a
//! plateau `Kt·ī = B·ω̄ + T_c·sgn ω̄ + T₀` (`T₀` a constant torque such as a current-sensor
//! offset, fitted when plateaus of both signs exist), so a weighted line through the
//! plateaus of both directions gives `B` and `T_c`.
//!
//! **Detection**: a sample is steady when the speed (smoothed at 5 Hz) changes by less
//! than 1 % + 0.3 rad/s over ±50 ms and the current carries no more high-frequency content
//! (rms of current minus its 5 Hz smoothing over ±50 ms) than twice the record's floor
//! (its 10th percentile: noise and loop chatter). A plateau is a run of steady samples of
//! one sign lasting at least 0.3 s; its first 20 % (at least 0.1 s) is dropped so that the
//! loop's integrator has settled. **Per plateau**: mean speed from the angle travelled
//! (the quantisation error is q over the plateau's length), mean current with its standard
//! error from 8 sub-blocks, mean acceleration from the speed at its ends (`J·ᾱ` is
//! subtracted when J is known). **Fit**: weighted least squares, weights `1/se²`; the
//! parameter covariance is scaled by the reduced χ² when the plateaus scatter more than
//! their standard errors (a model that does not fit).

use serde::Serialize;

use super::estimate::{Value, mean_std};
use super::fit::{Normal, solve};
use super::smoother::{kinematics, zero_phase_lowpass};

/// One constant-speed plateau.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Plateau {
    /// Start of the part used, s from the first sample.
    pub start_s: f64,
    /// End of the part used, s.
    pub end_s: f64,
    /// Mean speed, rad/s.
    pub speed: f64,
    /// Mean current, A.
    pub current: f64,
    /// Standard error of the mean current, A.
    pub current_se: f64,
    /// Mean acceleration, rad/s².
    pub accel: f64,
}

/// Friction from the plateaus.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlateauFit {
    /// Viscous friction B, N·m·s/rad.
    pub b: Value,
    /// Coulomb friction T_c, N·m.
    pub coulomb: Value,
    /// Constant torque T₀, N·m (only with plateaus in both directions).
    pub offset: Option<Value>,
    /// Reduced χ² of the plateaus about the line.
    pub chi2_red: f64,
    /// Degrees of freedom (plateaus − parameters).
    pub dof: usize,
}

/// Finds the plateaus of a record: raw angle `theta` (rad) and current (A) every `dt` s;
/// speeds below `min_speed` (rad/s) are not plateaus. The mean current leaves out the
/// samples marked in `gaps` (empty: none; the angle must be bridged across them, as
/// `calibrate_rig::fit::bridge_angle` does).
pub fn find(
    theta: &[f64],
    current: &[f64],
    dt: f64,
    min_speed: f64,
    gaps: &[bool],
) -> Vec<Plateau> {
    let n = theta.len().min(current.len());
    let h = ((0.05 / dt).round() as usize).max(1);
    if n < 4 * h {
        return Vec::new();
    }
    let w = kinematics(theta, dt, 5.0).omega;
    let i_slow = zero_phase_lowpass(current, 5.0, dt);
    // Local rms of the fast part of the current over ±h samples.
    let mut sq = vec![0.0; n + 1];
    for k in 0..n {
        sq[k + 1] = sq[k] + (current[k] - i_slow[k]).powi(2);
    }
    let rms: Vec<f64> = (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(h), (k + h + 1).min(n));
            ((sq[b] - sq[a]) / (b - a) as f64).sqrt()
        })
        .collect();
    let mut sorted = rms.clone();
    sorted.sort_by(f64::total_cmp);
    let floor = sorted[n / 10];
    let steady: Vec<bool> = (0..n)
        .map(|k| {
            if k < h || k + h >= n {
                return false;
            }
            let wk = w[k];
            wk.abs() >= min_speed.max(0.5)
                && (w[k + h] - w[k - h]).abs() <= 0.01 * wk.abs() + 0.3
                && rms[k] <= 2.0 * floor + 1e-12
        })
        .collect();
    let min_len = (0.3 / dt).ceil() as usize;
    let mut out = Vec::new();
    let mut k = 0;
    while k < n {
        if !steady[k] {
            k += 1;
            continue;
        }
        let s0 = k;
        let sign = w[k].signum();
        while k < n && steady[k] && w[k].signum() == sign {
            k += 1;
        }
        let len = k - s0;
        if len < min_len {
            continue;
        }
        let drop = ((0.2 * len as f64) as usize).max((0.1 / dt).ceil() as usize);
        let (a, b) = (s0 + drop, k - 1);
        if b <= a + 16 {
            continue;
        }
        let dur = (b - a) as f64 * dt;
        let speed = (theta[b] - theta[a]) / dur;
        let blocks = 8;
        let clean = |k: usize| !gaps.get(k).copied().unwrap_or(false);
        let means: Vec<f64> = (0..blocks)
            .filter_map(|q| {
                let (p0, p1) = (a + q * (b - a) / blocks, a + (q + 1) * (b - a) / blocks);
                let (sum, m) = (p0..p1)
                    .filter(|&k| clean(k))
                    .fold((0.0, 0usize), |(s, m), k| (s + current[k], m + 1));
                (m > 0).then(|| sum / m as f64)
            })
            .collect();
        if means.len() < 2 {
            continue;
        }
        let (mean, sd) = mean_std(&means);
        out.push(Plateau {
            start_s: a as f64 * dt,
            end_s: b as f64 * dt,
            speed,
            current: mean,
            current_se: sd / (means.len() as f64).sqrt(),
            accel: (w[b] - w[a]) / dur,
        });
    }
    out
}

/// Fits `Kt·ī − J·ᾱ = B·ω̄ + T_c·sgn ω̄ (+ T₀)` through `plateaus`; `j` (kg·m²) corrects
/// for a drifting speed when known. `None` with fewer plateaus than parameters + 1 or
/// when the speeds cannot separate B from T_c (a single speed).
pub fn fit(plateaus: &[Plateau], kt: f64, j: Option<f64>) -> Option<PlateauFit> {
    let both = plateaus.iter().any(|p| p.speed > 0.0) && plateaus.iter().any(|p| p.speed < 0.0);
    let np = if both { 3 } else { 2 };
    if plateaus.len() < np + 1 {
        return None;
    }
    // A floor on the standard error: the quantisation and integrator make a few µA noise
    // in the mean of a perfectly steady simulated plateau; never weight by 1/0.
    let floor = 1e-6 * plateaus.iter().map(|p| p.current.abs()).fold(0.0, f64::max);
    let mut n = Normal::new(np);
    for p in plateaus {
        let se = (kt * p.current_se).max(kt * floor).max(1e-15);
        let y = (kt * p.current - j.unwrap_or(0.0) * p.accel) / se;
        let mut x = vec![p.speed / se, p.speed.signum() / se];
        if both {
            x.push(1.0 / se);
        }
        n.add(&x, y);
    }
    let f = solve(&n, 1e-10)?;
    let dof = plateaus.len() - np;
    let chi2_red = f.rss / dof as f64;
    let scale = chi2_red.max(1.0);
    let sd = |i: usize| (f.inv_gram[(i, i)] * scale).sqrt();
    Some(PlateauFit {
        b: Value::new(f.p[0], sd(0)),
        coulomb: Value::new(f.p[1], sd(1)),
        offset: both.then(|| Value::new(f.p[2], sd(2))),
        chi2_red,
        dof,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic record: plateaus at ±40, ±90 rad/s (1 s each, joined by 0.1 s ramps) with
    /// the exact friction current plus noise; the fit returns B and T_c within 3σ and σ
    /// small.
    #[test]
    fn plateaus_give_friction_back() {
        let (dt, kt, b, tc, j) = (1e-3, 0.04, 6e-6, 5e-3, 1e-5);
        let q = 2.0 * std::f64::consts::PI / 2000.0;
        let speeds = [40.0, -40.0, 90.0, -90.0];
        let mut g = hil_models::random::Gaussian::new(4);
        let (mut th, mut w) = (0.0, 0.0);
        let (mut theta, mut cur) = (Vec::new(), Vec::new());
        for &s in &speeds {
            let ramp = 100;
            let dw = (s - w) / ramp as f64;
            for k in 0..1100 {
                if k < ramp {
                    w += dw;
                }
                th += w * dt;
                let a = if k < ramp { dw / dt } else { 0.0 };
                let i = (j * a + b * w + tc * w.signum()) / kt + 0.01 * g.sample();
                theta.push((th / q).floor() * q);
                cur.push(i);
            }
        }
        let found = find(&theta, &cur, dt, 2.0, &[]);
        assert_eq!(found.len(), 4, "{found:?}");
        for (p, s) in found.iter().zip(speeds) {
            assert!((p.speed - s).abs() < 0.05, "{p:?}");
            assert!(p.end_s - p.start_s > 0.4, "{p:?}");
        }
        let f = fit(&found, kt, Some(j)).unwrap();
        assert!((f.b.value - b).abs() < 3.0 * f.b.std + 1e-9, "{f:?}");
        assert!(
            (f.coulomb.value - tc).abs() < 3.0 * f.coulomb.std + 1e-9,
            "{f:?}"
        );
        // σ_B ≈ Kt·σ_i/√(samples per plateau)/Δω ≈ 3e-7 here.
        assert!(f.b.std / b < 0.1 && f.coulomb.std / tc < 0.02, "{f:?}");
        assert!(f.offset.unwrap().value.abs() < 3.0 * f.offset.unwrap().std + 1e-9);
        // One direction only: no offset term; a single speed is not enough.
        assert!(fit(&found[..1], kt, None).is_none());
        let pos: Vec<Plateau> = found.iter().filter(|p| p.speed > 0.0).copied().collect();
        assert!(
            fit(&pos, kt, None).is_none(),
            "two plateaus cannot give 2 parameters with a dof"
        );
    }
}
