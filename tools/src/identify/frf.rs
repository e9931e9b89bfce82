//! Frequency response from current to speed: the H1 estimate with coherence, and the
//! sampled-model response the parametric fits compare it with.
//!
//! **H1** (Welch): the record is cut into Hann windows of `nseg` samples with 50 % overlap
//! (windows that contain a speed reversal, where Coulomb friction makes the plant
//! nonlinear, are skipped); with `U`, `Y` the windowed DFTs of the current and the speed,
//! `H1 = ΣU*Y / Σ|U|²` and the coherence `γ² = |ΣU*Y|² / (Σ|U|² Σ|Y|²)`. Over `n_d`
//! windows the relative standard deviation of |H1| (and the phase's, in rad) is
//! `√(1 − γ²) / (|γ| √(2 n_d))` (Bendat & Piersol). Only bins that the excitation reaches
//! (input power within 30 dB of the strongest bin) are kept.
//!
//! **Multisine** ([`h1_lines`]): when the input is a few lines, Welch bins next to a line
//! hold that line's leakage, so their H1 is the response at the line, not at the bin (a few
//! % off at low frequency where the response falls as 1/f). The lines are then found
//! ([`multisine_lines`]) and each window is fitted jointly at their exact frequencies.
//!
//! **Speed** here is the backward difference of the (unsmoothed) angle,
//! `y_k = (θ_k − θ_{k−1})/T`, whose response `(1 − z⁻¹)/T` is part of the model.
//!
//! **Sampled model** ([`sampled`]): with the current held over each period and the angle
//! sampled, a continuous plant `G(s)` from torque to angle appears in the samples as
//! `G_d(e^{jωT}) = (1 − e^{−jωT}) Σ_m G(jν_m)/(jν_m T)`, `ν_m = ω + 2πm/T` (the aliases of a
//! zero-order hold; summed for |m| ≤ 200, which leaves < 10⁻⁵ below 0.4/T for a plant
//! falling as 1/s²).
//! With the column's timing shift `s` ([`super::timing`]) and the speed difference, the
//! measured H1 is compared with `G_d · z^s · (1 − z⁻¹)/T`.

use std::f64::consts::PI;

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use serde::Serialize;

/// One point of a measured frequency response (speed per current, rad/s per A).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrfPoint {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Real part, rad/s per A.
    pub re: f64,
    /// Imaginary part, rad/s per A.
    pub im: f64,
    /// Magnitude, rad/s per A.
    pub magnitude: f64,
    /// Phase, degrees.
    pub phase_deg: f64,
    /// Coherence γ² (for a sine fit: the share of the speed's variance at that line).
    pub coherence: f64,
    /// Relative standard deviation of the magnitude (and of the phase, in rad).
    pub std_rel: f64,
}

impl FrfPoint {
    /// A point from a complex value.
    pub fn new(freq_hz: f64, h: Complex<f64>, coherence: f64, std_rel: f64) -> FrfPoint {
        FrfPoint {
            freq_hz,
            re: h.re,
            im: h.im,
            magnitude: h.norm(),
            phase_deg: h.arg().to_degrees(),
            coherence,
            std_rel,
        }
    }

    /// The complex value.
    pub fn h(&self) -> Complex<f64> {
        Complex::new(self.re, self.im)
    }
}

/// Residuals of a model fit to measured points, for Levenberg–Marquardt: per point the
/// log-magnitude and the phase of `H / model(f)`, each divided by the point's relative σ
/// (floored at 10⁻⁴), so that every decade of a Bode plot weighs by its coherence.
pub fn log_residuals(points: &[&FrfPoint], model: impl Fn(f64) -> Complex<f64>) -> Vec<f64> {
    let mut r = Vec::with_capacity(2 * points.len());
    for q in points {
        let l = (q.h() / model(q.freq_hz)).ln();
        let s = q.std_rel.max(1e-4);
        r.push(l.re / s);
        r.push(l.im / s);
    }
    r
}

/// Relative standard deviation of an H1 magnitude from `windows` averages at coherence `g2`.
pub fn h1_std_rel(g2: f64, windows: usize) -> f64 {
    let g2 = g2.clamp(1e-12, 1.0);
    ((1.0 - g2) / (g2 * 2.0 * windows.max(1) as f64)).sqrt()
}

/// The H1 estimate of a record.
#[derive(Debug, Clone, PartialEq)]
pub struct H1 {
    /// Points at the excited bins, by increasing frequency.
    pub points: Vec<FrfPoint>,
    /// Windows averaged.
    pub windows: usize,
    /// Window length, samples.
    pub nseg: usize,
}

/// H1 and coherence from input `u` to output `y` (both sampled every `dt` s) over Hann
/// windows of `nseg` samples with 50 % overlap; a window is used only if every sample in it
/// is `usable`. `None` when fewer than 2 windows are usable.
pub fn h1(u: &[f64], y: &[f64], usable: &[bool], dt: f64, nseg: usize) -> Option<H1> {
    let n = u.len().min(y.len()).min(usable.len());
    if nseg < 16 || n < nseg {
        return None;
    }
    let hop = nseg / 2;
    let fft = FftPlanner::<f64>::new().plan_fft_forward(nseg);
    let hann: Vec<f64> = (0..nseg)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * (i as f64 + 0.5) / nseg as f64).cos())
        .collect();
    let bins = nseg / 2;
    let (mut suu, mut syy) = (vec![0.0; bins], vec![0.0; bins]);
    let mut suy = vec![Complex::new(0.0, 0.0); bins];
    let mut windows = 0;
    let mut start = 0;
    // Prefix sums of unusable samples: a window is usable when it holds none.
    let mut bad = vec![0usize; n + 1];
    for k in 0..n {
        bad[k + 1] = bad[k] + usize::from(!usable[k]);
    }
    let detrended = |x: &[f64]| -> Vec<Complex<f64>> {
        // Remove the least-squares line (the mean speed and a slow drift).
        let m = x.len() as f64;
        let c = (m - 1.0) / 2.0;
        let mean = x.iter().sum::<f64>() / m;
        let (sxy, sxx) = x.iter().enumerate().fold((0.0, 0.0), |(a, b), (i, v)| {
            let d = i as f64 - c;
            (a + d * (v - mean), b + d * d)
        });
        let slope = sxy / sxx;
        x.iter()
            .enumerate()
            .zip(&hann)
            .map(|((i, v), w)| Complex::new((v - mean - slope * (i as f64 - c)) * w, 0.0))
            .collect()
    };
    while start + nseg <= n {
        if bad[start + nseg] == bad[start] {
            let mut uu = detrended(&u[start..start + nseg]);
            let mut yy = detrended(&y[start..start + nseg]);
            fft.process(&mut uu);
            fft.process(&mut yy);
            for k in 0..bins {
                suu[k] += uu[k].norm_sqr();
                syy[k] += yy[k].norm_sqr();
                suy[k] += uu[k].conj() * yy[k];
            }
            windows += 1;
        }
        start += hop;
    }
    if windows < 2 {
        return None;
    }
    let peak = suu[2..].iter().copied().fold(0.0, f64::max);
    if peak <= 0.0 {
        return None;
    }
    let df = 1.0 / (nseg as f64 * dt);
    let points = (2..bins)
        .filter(|&k| suu[k] >= 1e-3 * peak && syy[k] > 0.0)
        .map(|k| {
            let h = suy[k] / suu[k];
            let g2 = (suy[k].norm_sqr() / (suu[k] * syy[k])).min(1.0);
            FrfPoint::new(k as f64 * df, h, g2, h1_std_rel(g2, windows))
        })
        .collect();
    Some(H1 {
        points,
        windows,
        nseg,
    })
}

/// The longest run of `true` in `mask`, as a half-open range `(from, to)`.
pub fn longest_run(mask: &[bool]) -> (usize, usize) {
    let (mut best, mut start) = ((0, 0), None);
    for k in 0..=mask.len() {
        match (k < mask.len() && mask[k], start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                if k - s > best.1 - best.0 {
                    best = (s, k);
                }
                start = None;
            }
            _ => {}
        }
    }
    best
}

/// The lines of a multisine in `u`: the excited lines of the longest stretch of usable
/// samples ([`crate::impedance::lines::find_lines`]), when at most 60 lines hold at least
/// half of that stretch's variance (else the input is broadband: `None`).
pub fn multisine_lines(u: &[f64], usable: &[bool], dt: f64) -> Option<Vec<f64>> {
    let best = longest_run(&usable[..u.len().min(usable.len())]);
    let seg = &u[best.0..best.1];
    if (seg.len() as f64) * dt < 2.0 || spectral_peaks(seg, 0.05) > 60 {
        return None;
    }
    let lines = crate::impedance::lines::find_lines(seg, dt)?.freqs();
    if lines.is_empty() || lines.len() > 60 {
        return None;
    }
    let t: Vec<f64> = (0..seg.len()).map(|k| k as f64 * dt).collect();
    let amps = &crate::impedance::line_amplitudes(&t, &[seg], &lines)[0];
    let line_power: f64 = amps.iter().map(|c| 0.5 * c.norm_sqr()).sum();
    let mean = seg.iter().sum::<f64>() / seg.len() as f64;
    let var = seg.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / seg.len() as f64;
    (line_power.is_finite() && line_power >= 0.5 * var).then_some(lines)
}

/// Magnitudes of the Hann-windowed, mean-removed spectrum of `x` zero-padded to the power
/// of two at or above `pad·len` (bins `0..m/2` of `m` points).
pub fn hann_spectrum(x: &[f64], pad: usize) -> Vec<f64> {
    let n = x.len();
    let m = (pad * n).next_power_of_two();
    let mean = x.iter().sum::<f64>() / n as f64;
    let mut buf: Vec<Complex<f64>> = x
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let w = 0.5 - 0.5 * (2.0 * PI * (i as f64 + 0.5) / n as f64).cos();
            Complex::new((v - mean) * w, 0.0)
        })
        .collect();
    buf.resize(m, Complex::new(0.0, 0.0));
    FftPlanner::<f64>::new()
        .plan_fft_forward(m)
        .process(&mut buf);
    buf[..m / 2].iter().map(|c| c.norm()).collect()
}

/// Local maxima of the Hann spectrum of `x` (4× zero-padded, above 2 native bins) that
/// reach `rel` of the largest: a few for a multisine, hundreds for a broadband signal.
fn spectral_peaks(x: &[f64], rel: f64) -> usize {
    let mag = hann_spectrum(x, 4);
    let lo = (4 * mag.len() / x.len()).max(1);
    let peak = mag[lo.min(mag.len())..].iter().copied().fold(0.0, f64::max);
    (lo..mag.len().saturating_sub(1))
        .filter(|&i| mag[i] >= rel * peak && mag[i] > mag[i - 1] && mag[i] >= mag[i + 1])
        .count()
}

/// H1 and coherence at the exact frequencies `lines` (Hz) of a multisine: every
/// non-overlapping window of `len` usable samples is fitted jointly for all lines (with an
/// offset and a drift, [`crate::impedance::line_amplitudes`]: no leakage between lines or
/// into neighbouring bins), and the line amplitudes are averaged as in [`h1`]. Samples not
/// `clean` (empty: all are) are left out of their window's fit, and a window with more
/// than a tenth of them is not used. `None` with fewer than 2 windows.
pub fn h1_lines(
    u: &[f64],
    y: &[f64],
    usable: &[bool],
    clean: &[bool],
    dt: f64,
    lines: &[f64],
    len: usize,
) -> Option<H1> {
    let n = u.len().min(y.len()).min(usable.len());
    let m = lines.len();
    let (mut suu, mut syy) = (vec![0.0; m], vec![0.0; m]);
    let mut suy = vec![Complex::new(0.0, 0.0); m];
    let t: Vec<f64> = (0..len).map(|k| k as f64 * dt).collect();
    let mut windows = 0;
    let mut s = 0;
    while s + len <= n {
        let kept = clean
            .get(s..s + len)
            .map_or(len, |c| c.iter().filter(|&&c| c).count());
        if !usable[s..s + len].iter().all(|&b| b) || 10 * kept < 9 * len {
            s += len / 4;
            continue;
        }
        let a = if kept == len {
            crate::impedance::line_amplitudes(&t, &[&u[s..s + len], &y[s..s + len]], lines)
        } else {
            // The joint sine fit over the clean samples only (it needs no uniform grid).
            let pick = |x: &[f64]| -> Vec<f64> {
                (0..len).filter(|&k| clean[s + k]).map(|k| x[k]).collect()
            };
            let (tk, uk, yk) = (pick(&t), pick(&u[s..s + len]), pick(&y[s..s + len]));
            crate::impedance::line_amplitudes(&tk, &[&uk, &yk], lines)
        };
        if a[0].iter().chain(&a[1]).all(|c| c.re.is_finite()) {
            for k in 0..m {
                suu[k] += a[0][k].norm_sqr();
                syy[k] += a[1][k].norm_sqr();
                suy[k] += a[0][k].conj() * a[1][k];
            }
            windows += 1;
        }
        s += len;
    }
    if windows < 2 {
        return None;
    }
    let points = (0..m)
        .filter(|&k| suu[k] > 0.0 && syy[k] > 0.0)
        .map(|k| {
            let h = suy[k] / suu[k];
            let g2 = (suy[k].norm_sqr() / (suu[k] * syy[k])).min(1.0);
            FrfPoint::new(lines[k], h, g2, h1_std_rel(g2, windows))
        })
        .collect();
    Some(H1 {
        points,
        windows,
        nseg: len,
    })
}

/// The backward-difference speed of an angle record, rad/s (the first sample copies the
/// second).
pub fn difference_speed(theta: &[f64], dt: f64) -> Vec<f64> {
    let mut w: Vec<f64> = (0..theta.len())
        .map(|k| {
            if k == 0 {
                0.0
            } else {
                (theta[k] - theta[k - 1]) / dt
            }
        })
        .collect();
    if w.len() > 1 {
        w[0] = w[1];
    }
    w
}

/// The measured-speed response (rad/s per A) that a continuous plant `g` from current to
/// angle (rad/A, a function of `s` in rad/s) shows at `f_hz` in records sampled every `dt`
/// with timing shift `shift` (samples; see the module doc).
pub fn sampled(
    g: &dyn Fn(Complex<f64>) -> Complex<f64>,
    f_hz: f64,
    dt: f64,
    shift: f64,
) -> Complex<f64> {
    let w = 2.0 * PI * f_hz;
    let ws = 2.0 * PI / dt;
    let one = Complex::new(1.0, 0.0);
    let z_inv = Complex::from_polar(1.0, -w * dt);
    let mut sum = Complex::new(0.0, 0.0);
    for m in -200i32..=200 {
        let nu = w + m as f64 * ws;
        if nu == 0.0 {
            continue;
        }
        let s = Complex::new(0.0, nu);
        sum += g(s) / (s * dt);
    }
    let gd = (one - z_inv) * sum;
    gd * Complex::from_polar(1.0, w * dt * shift) * (one - z_inv) / dt
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The alias sum for a double integrator K/s² equals the closed-form ZOH equivalent
    /// K T²/2 · (z + 1)/(z − 1)².
    #[test]
    fn sampled_double_integrator_matches_the_zoh_formula() {
        let (k, dt) = (3.0, 1e-3);
        for f in [1.0, 37.0, 150.0, 400.0] {
            let g = |s: Complex<f64>| Complex::new(k, 0.0) / (s * s);
            let got = sampled(&g, f, dt, 0.0);
            let z = Complex::from_polar(1.0, 2.0 * PI * f * dt);
            let one = Complex::new(1.0, 0.0);
            let gd = (z + one) / ((z - one) * (z - one)) * (k * dt * dt / 2.0);
            let expect = gd * (one - one / z) / dt;
            assert!(
                ((got - expect) / expect).norm() < 1e-5,
                "{f} Hz: {got} vs {expect}"
            );
        }
    }

    /// H1 of a noisy record of a known discrete system: magnitude within the predicted
    /// uncertainty, coherence near 1 at the excited lines and the noise-only bins dropped.
    #[test]
    fn h1_recovers_a_first_order_lag() {
        let dt = 1e-3;
        let n = 40_000;
        let mut g = hil_models::random::Gaussian::new(9);
        let lines = [5.0, 10.0, 20.0, 40.0, 80.0];
        let u: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                lines
                    .iter()
                    .enumerate()
                    .map(|(m, f)| (2.0 * PI * f * t + m as f64).sin())
                    .sum::<f64>()
            })
            .collect();
        // y_k = a y_{k−1} + (1 − a) u_{k−1} + noise.
        let a: f64 = 0.9;
        let mut y = vec![0.0; n];
        for k in 1..n {
            y[k] = a * y[k - 1] + (1.0 - a) * u[k - 1];
        }
        for v in &mut y {
            *v += 0.01 * g.sample();
        }
        let est = h1(&u, &y, &vec![true; n], dt, 2000).unwrap();
        assert_eq!(est.windows, 39);
        let mut found = 0;
        for p in &est.points {
            let z = Complex::from_polar(1.0, 2.0 * PI * p.freq_hz * dt);
            let expect = Complex::new(1.0 - a, 0.0) / (z - a);
            if lines.contains(&p.freq_hz) {
                found += 1;
                assert!(p.coherence > 0.99, "{p:?}");
                let rel = ((p.h() - expect) / expect).norm();
                assert!(
                    rel < 5.0 * p.std_rel + 1e-6,
                    "{} Hz: {rel} vs σ {}",
                    p.freq_hz,
                    p.std_rel
                );
            }
        }
        assert_eq!(found, lines.len());
        // Bins between the lines' leakage carry no input power and are not kept.
        assert!(
            est.points
                .iter()
                .all(|p| lines.iter().any(|f| (p.freq_hz - f).abs() <= 1.0))
        );
        // At the exact lines: the lines are found, and the joint fit per window gives the
        // response within the same uncertainty.
        let usable = vec![true; n];
        let found = multisine_lines(&u, &usable, dt).unwrap();
        assert_eq!(found.len(), lines.len(), "{found:?}");
        let at = h1_lines(&u, &y, &usable, &[], dt, &found, 2000).unwrap();
        assert_eq!(at.windows, 20);
        for (p, f) in at.points.iter().zip(lines) {
            assert!((p.freq_hz - f).abs() < 1e-3, "{p:?}");
            let z = Complex::from_polar(1.0, 2.0 * PI * f * dt);
            let expect = Complex::new(1.0 - a, 0.0) / (z - a);
            let rel = ((p.h() - expect) / expect).norm();
            assert!(
                rel < 5.0 * p.std_rel + 1e-6,
                "{f} Hz: {rel} vs σ {}",
                p.std_rel
            );
        }
        // Samples that are no measurement (every 61st and its neighbour: 3 %) left out of
        // each window's fit: the same response; a window with more than a tenth gone is
        // not used.
        let clean: Vec<bool> = (0..n).map(|k| k % 61 > 1).collect();
        let gapped = h1_lines(&u, &y, &usable, &clean, dt, &found, 2000).unwrap();
        assert_eq!(gapped.windows, 20);
        for (p, q) in gapped.points.iter().zip(&at.points) {
            let rel = ((p.h() - q.h()) / q.h()).norm();
            assert!(rel < 5.0 * q.std_rel + 1e-6, "{} Hz: {rel}", q.freq_hz);
        }
        let mut holed = clean.clone();
        for c in &mut holed[..1000] {
            *c = false;
        }
        let fewer = h1_lines(&u, &y, &usable, &holed, dt, &found, 2000).unwrap();
        assert_eq!(fewer.windows, 19);
        let noise: Vec<f64> = (0..n).map(|_| g.sample()).collect();
        assert!(multisine_lines(&noise, &usable, dt).is_none());
    }
}
