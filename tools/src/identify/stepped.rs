//! Stepped sines: one frequency at a time, each measured by a sine fit.
//!
//! **Detection**: the current is cut into windows of 0.5 s (hop 0.25 s); a window is a tone
//! when one spectral line (±1 bin of an 8× zero-padded Hann spectrum) holds ≥ 60 % of its
//! power. Consecutive tone windows within `max(1/(2W), 3 %)` of each other form a step, and a
//! step is kept when the fitted sine explains ≥ 80 % of the current's variance in it and the
//! least-squares frequencies of its two halves agree within a tenth of their resolution (a
//! chirp sweeps on and fails that). Three steps or more make a stepped sine.
//!
//! **Per step** (first 20 % dropped as transient): the frequency is refined by a
//! golden-section search for the least residual of the current's sine fit (within the main
//! lobe, ±0.8/length), then the current and the speed
//! are fitted jointly with an offset and a drift ([`crate::impedance::line_amplitudes`],
//! exact for a steady sinusoid whatever the length). H = C_speed / C_current. Coherence
//! and uncertainty are those of H1 over the step's sub-blocks (2 to 8, each of at least
//! 3 periods), with the line amplitudes of each sub-block in place of DFT bins.

use std::f64::consts::PI;

use rustfft::num_complex::Complex;

use super::frf::{FrfPoint, h1_std_rel, hann_spectrum};
use crate::impedance::line_amplitudes;

/// One detected step: sample range and rough frequency (Hz).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Step {
    from: usize,
    to: usize,
    freq_hz: f64,
}

/// The frequency (Hz) of `x` if one line (±1 native bin) holds ≥ 60 % of its power.
fn tone(x: &[f64], dt: f64) -> Option<f64> {
    let n = x.len();
    let p: Vec<f64> = hann_spectrum(x, 8).iter().map(|m| m * m).collect();
    let m = 2 * p.len();
    let lo = (2.0 * m as f64 / n as f64).ceil() as usize; // above 2 native bins
    let total: f64 = p[lo.min(p.len())..].iter().sum();
    if total <= 0.0 {
        return None;
    }
    let (k, _) = p
        .iter()
        .enumerate()
        .skip(lo)
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    let half = m / n; // ±1 native bin in padded bins
    let line: f64 = p[k.saturating_sub(half)..(k + half + 1).min(p.len())]
        .iter()
        .sum();
    (line >= 0.6 * total).then_some(k as f64 / (m as f64 * dt))
}

fn fit_one(t: &[f64], u: &[f64], y: &[f64], f: f64) -> (Complex<f64>, Complex<f64>) {
    let a = line_amplitudes(t, &[u, y], &[f]);
    (a[0][0], a[1][0])
}

/// Variance of `x` about a line (offset + drift) fitted over `t`.
fn var_about_line(t: &[f64], x: &[f64]) -> f64 {
    let n = t.len() as f64;
    let (mt, mx) = (t.iter().sum::<f64>() / n, x.iter().sum::<f64>() / n);
    let (sxy, sxx) = t.iter().zip(x).fold((0.0, 0.0), |(a, b), (ti, xi)| {
        (a + (ti - mt) * (xi - mx), b + (ti - mt).powi(2))
    });
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    x.iter()
        .zip(t)
        .map(|(xi, ti)| (xi - mx - slope * (ti - mt)).powi(2))
        .sum::<f64>()
        / n
}

/// Variance left in `x` after the sine at `f` (with offset and drift) is fitted.
fn residual_var(t: &[f64], x: &[f64], f: f64) -> f64 {
    let c = line_amplitudes(t, &[x], &[f])[0][0];
    if !c.re.is_finite() {
        return f64::INFINITY;
    }
    let w = 2.0 * PI * f;
    let r: Vec<f64> = t
        .iter()
        .zip(x)
        .map(|(ti, xi)| xi - (c * Complex::from_polar(1.0, w * ti)).re)
        .collect();
    var_about_line(t, &r)
}

/// Share of the variance of `x` (about a line) that the sine at `f` explains.
fn explained(t: &[f64], x: &[f64], f: f64) -> f64 {
    let var = var_about_line(t, x);
    if var <= 0.0 {
        return 0.0;
    }
    (1.0 - residual_var(t, x, f) / var).clamp(0.0, 1.0)
}

/// The frequency within `f0 ± span` whose sine fit leaves the least residual (the
/// least-squares frequency), by golden-section search.
fn refine(t: &[f64], u: &[f64], f0: f64, span: f64) -> f64 {
    let cost = |f: f64| residual_var(t, u, f);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = ((f0 - span).max(1e-3), f0 + span);
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (cost(c), cost(d));
    for _ in 0..40 {
        if fc < fd {
            b = d;
            (d, fd) = (c, fc);
            c = b - g * (b - a);
            fc = cost(c);
        } else {
            a = c;
            (c, fc) = (d, fd);
            d = a + g * (b - a);
            fd = cost(d);
        }
    }
    0.5 * (a + b)
}

/// The steps of a stepped sine in current `u` (usable samples only), or none when the
/// record is not one.
fn steps(u: &[f64], usable: &[bool], dt: f64) -> Vec<Step> {
    let n = u.len();
    let w = ((0.5 / dt).round() as usize).max(64);
    let hop = w / 2;
    let mut tones: Vec<(usize, f64)> = Vec::new();
    let mut s = 0;
    while s + w <= n {
        if usable[s..s + w].iter().all(|&b| b)
            && let Some(f) = tone(&u[s..s + w], dt)
        {
            tones.push((s, f));
        }
        s += hop;
    }
    let tol = |f: f64| (0.5 / (w as f64 * dt)).max(0.03 * f);
    let mut out: Vec<Step> = Vec::new();
    let mut i = 0;
    while i < tones.len() {
        let (s0, f0) = tones[i];
        let mut j = i + 1;
        while j < tones.len()
            && tones[j].0 == tones[j - 1].0 + hop
            && (tones[j].1 - f0).abs() <= tol(f0)
        {
            j += 1;
        }
        if j - i >= 2 {
            // A window may straddle the change of step: keep its middle half only.
            out.push(Step {
                from: s0 + hop / 2,
                to: tones[j - 1].0 + w - hop / 2,
                freq_hz: f0,
            });
        }
        i = j;
    }
    let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
    out.retain(|st| {
        let (a, b) = (st.from, st.to);
        let span = 0.8 / ((b - a) as f64 * dt);
        let f = refine(&t[a..b], &u[a..b], st.freq_hz, span);
        if explained(&t[a..b], &u[a..b], f) < 0.8 {
            return false;
        }
        // One frequency throughout: the halves agree within a tenth of their resolution
        // (a sweep moves on).
        let m = (a + b) / 2;
        let half = (m - a) as f64 * dt;
        let f1 = refine(&t[a..m], &u[a..m], f, 1.6 / half);
        let f2 = refine(&t[m..b], &u[m..b], f, 1.6 / half);
        (f1 - f2).abs() <= (0.1 / half).max(0.002 * f)
    });
    if out.len() >= 3 { out } else { Vec::new() }
}

/// Frequency-response points of a stepped sine from current `u` (A) to speed `y` (rad/s),
/// or an empty list when the record is not a stepped sine.
pub fn stepped_sine(u: &[f64], y: &[f64], usable: &[bool], dt: f64) -> Vec<FrfPoint> {
    let n = u.len().min(y.len()).min(usable.len());
    let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
    let mut out = Vec::new();
    for st in steps(&u[..n], &usable[..n], dt) {
        let from = st.from + (st.to - st.from) / 5;
        let (tt, uu, yy) = (&t[from..st.to], &u[from..st.to], &y[from..st.to]);
        let f = refine(tt, uu, st.freq_hz, 0.8 / (tt.len() as f64 * dt));
        let (cu, cy) = fit_one(tt, uu, yy, f);
        let h = cy / cu;
        if !h.re.is_finite() {
            continue;
        }
        // Coherence and uncertainty as for H1, over sub-blocks of at least 3 periods.
        let blocks = ((tt.len() as f64 * dt * f / 3.0).floor() as usize).clamp(2, 8);
        let len = tt.len() / blocks;
        let (mut suu, mut syy) = (0.0, 0.0);
        let mut suy = Complex::new(0.0, 0.0);
        for b in 0..blocks {
            let r = b * len..(b + 1) * len;
            let (cu, cy) = fit_one(&tt[r.clone()], &uu[r.clone()], &yy[r], f);
            if cu.re.is_finite() && cy.re.is_finite() {
                suu += cu.norm_sqr();
                syy += cy.norm_sqr();
                suy += cu.conj() * cy;
            }
        }
        let g2 = if suu > 0.0 && syy > 0.0 {
            (suy.norm_sqr() / (suu * syy)).min(1.0)
        } else {
            0.0
        };
        out.push(FrfPoint::new(f, h, g2, h1_std_rel(g2, blocks).max(1e-4)));
    }
    out.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stepped sine through a known first-order system: every step is found and measured
    /// within 0.5 %; a multisine record is not taken for a stepped sine.
    #[test]
    fn steps_are_found_and_measured() {
        let dt = 1e-3;
        let freqs = [4.0, 9.0, 23.0, 61.0, 140.0];
        let dwell = 2.0;
        let n = (freqs.len() as f64 * dwell / dt) as usize;
        let mut g = hil_models::random::Gaussian::new(1);
        let u: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                let s = ((t / dwell) as usize).min(freqs.len() - 1);
                0.2 * (2.0 * PI * freqs[s] * (t - s as f64 * dwell)).sin() + 0.005 * g.sample()
            })
            .collect();
        // y = first-order low-pass of u (exact discrete), pole 0.95.
        let a = 0.95;
        let mut y = vec![0.0; n];
        for k in 1..n {
            y[k] = a * y[k - 1] + (1.0 - a) * u[k - 1];
        }
        let pts = stepped_sine(&u, &y, &vec![true; n], dt);
        assert_eq!(pts.len(), freqs.len(), "{pts:?}");
        for (p, f) in pts.iter().zip(freqs) {
            assert!((p.freq_hz - f).abs() < 0.01, "{p:?}");
            let z = Complex::from_polar(1.0, 2.0 * PI * f * dt);
            let expect = Complex::new(1.0 - a, 0.0) / (z - a);
            let rel = ((p.h() - expect) / expect).norm();
            assert!(rel < 0.005, "{f} Hz: error {rel}");
            assert!(p.coherence > 0.95, "{p:?}");
        }
        let ms: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                freqs.iter().map(|f| (2.0 * PI * f * t).sin()).sum::<f64>()
            })
            .collect();
        assert!(stepped_sine(&ms, &ms, &vec![true; n], dt).is_empty());
    }
}
