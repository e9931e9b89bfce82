//! Finding the excited lines of a multisine when `--freqs` is not given.
//!
//! A multisine line is sharp and steady: in every one of several windows of the record it
//! stands far above the spectrum's floor at the same frequency. Noise peaks do not (a
//! periodogram bin of white noise exceeds 100× the lower quartile of its neighbours, about
//! 0.29 of their mean, with probability e^(−28.8) ≈ 3e-13 per window), nor does a chirp
//! (its energy moves from window to window) or a step (broadband). So the record is cut
//! into [`WINDOWS`] half-overlapping Hann windows (each 2/5 of the record), a line is a bin
//! whose power is at least [`MIN_LINE_TO_FLOOR`] times the local floor (that quartile on
//! either side, the main lobe left out, geometric mean of the two) in *every* window, and its frequency is then refined on the whole
//! record. Lines closer than two window bins to DC are not searched. Products of a
//! nonlinearity (and the side lobes of strong lines) are steady too; lines more than
//! [`MAX_BELOW_STRONGEST`] below the strongest one are taken for such, not for excitation.

use std::f64::consts::PI;

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;

use super::fit::{cholesky, cholesky_solve, line_amplitudes};

/// Power ratio a line must reach over the local floor in every window (20 dB).
pub const MIN_LINE_TO_FLOOR: f64 = 100.0;
/// Power ratio below the strongest line under which a steady line is taken for a
/// distortion product rather than an excited line (20 dB: a tenth of its amplitude).
pub const MAX_BELOW_STRONGEST: f64 = 100.0;
/// Number of half-overlapping windows the record is cut into.
pub const WINDOWS: usize = 4;
/// First window bin searched (the bins below hold the offset and drift).
const FIRST_BIN: usize = 2;
/// Fewest samples per window for a search.
pub const MIN_WINDOW: usize = 64;

/// A steady spectral line found in a record.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    /// Frequency (Hz), refined on the whole record.
    pub freq_hz: f64,
    /// Power over the local floor in the weakest window (ratio, not dB).
    pub min_line_to_floor: f64,
    /// Mean power in the windows, relative to the strongest line found (≤ 1).
    pub relative_power: f64,
}

/// What a search found: the excited lines and what was looked at.
#[derive(Debug, Clone, PartialEq)]
pub struct LineSearch {
    /// The excited lines, by increasing frequency.
    pub lines: Vec<Line>,
    /// Steady lines left out as distortion products (more than [`MAX_BELOW_STRONGEST`]
    /// below the strongest).
    pub weak: Vec<Line>,
    /// Windows the record was cut into.
    pub windows: usize,
    /// Frequency resolution of a window (Hz).
    pub resolution_hz: f64,
    /// Lowest frequency searched (Hz): two window bins, so lines below are not found.
    pub lowest_hz: f64,
    /// The bin that came closest to being a line when none was found: its frequency (Hz)
    /// and its power over the floor in its weakest window.
    pub best_miss: Option<(f64, f64)>,
}

impl LineSearch {
    /// The excited frequencies (Hz).
    pub fn freqs(&self) -> Vec<f64> {
        self.lines.iter().map(|l| l.freq_hz).collect()
    }
}

/// Searches `y`, sampled every `dt` s, for steady excited lines (see the module docs);
/// `None` when the record is too short for [`WINDOWS`] windows of [`MIN_WINDOW`] samples.
pub fn find_lines(y: &[f64], dt: f64) -> Option<LineSearch> {
    let n = y.len();
    let len = 2 * n / (WINDOWS + 1);
    if len < MIN_WINDOW {
        return None;
    }
    let hop = len / 2;
    let hann: Vec<f64> = (0..len)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * (i as f64 + 0.5) / len as f64).cos())
        .collect();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(len);
    let half = len / 2;
    let mut power: Vec<Vec<f64>> = Vec::with_capacity(WINDOWS);
    for w in 0..WINDOWS {
        let seg = &y[w * hop..w * hop + len];
        let detrended = detrend(seg);
        let mut buf: Vec<Complex<f64>> = detrended
            .iter()
            .zip(&hann)
            .map(|(v, h)| Complex::new(v * h, 0.0))
            .collect();
        fft.process(&mut buf);
        power.push(buf[..=half].iter().map(|c| c.norm_sqr()).collect());
    }
    // Local floor per window and bin: the lower quartile of the bins 4..=32 away on each
    // side (a quartile, not the median, so that the skirts of strong neighbouring lines do
    // not raise it), the geometric mean of the two sides (so that a bin on a slope of the
    // spectrum is compared with the slope there, not with its low side); a side with fewer
    // than 6 bins (near DC or Nyquist) is left out.
    let (near, far, min_side) = (3usize, 32usize, 6usize);
    let quartile = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v.len() >= min_side).then(|| v[v.len() / 4])
    };
    let floors: Vec<Vec<f64>> = power
        .iter()
        .map(|p| {
            (0..=half)
                .map(|k| {
                    let left: Vec<f64> = (k.saturating_sub(far).max(1)..k.saturating_sub(near))
                        .map(|j| p[j])
                        .collect();
                    let right: Vec<f64> = ((k + near + 1).min(half + 1)..=(k + far).min(half))
                        .map(|j| p[j])
                        .collect();
                    match (quartile(left), quartile(right)) {
                        (Some(a), Some(b)) => (a * b).sqrt(),
                        (Some(a), None) | (None, Some(a)) => a,
                        (None, None) => f64::INFINITY,
                    }
                })
                .collect()
        })
        .collect();
    let mean: Vec<f64> = (0..=half)
        .map(|k| power.iter().map(|p| p[k]).sum::<f64>() / WINDOWS as f64)
        .collect();
    // Candidates: local maxima of the mean power (DC and its lobe left out).
    let mut found: Vec<(usize, f64)> = Vec::new();
    let mut best_miss: Option<(usize, f64)> = None;
    for k in FIRST_BIN..half {
        if !(mean[k] > 0.0 && mean[k] >= mean[k - 1] && mean[k] > mean[k + 1]) {
            continue;
        }
        // A line between two bins splits its power; take the stronger neighbour too.
        let weakest = (0..WINDOWS)
            .map(|w| {
                let p = power[w][k - 1].max(power[w][k]).max(power[w][k + 1]);
                p / floors[w][k]
            })
            .fold(f64::INFINITY, f64::min);
        if weakest >= MIN_LINE_TO_FLOOR {
            found.push((k, weakest));
        } else if weakest.is_finite() && best_miss.is_none_or(|(_, r)| weakest > r) {
            best_miss = Some((k, weakest));
        }
    }
    let bin = 1.0 / (len as f64 * dt);
    let strongest = found.iter().map(|&(k, _)| mean[k]).fold(0.0, f64::max);
    let (mut lines, mut weak) = (Vec::new(), Vec::new());
    for &(k, ratio) in &found {
        let line = Line {
            freq_hz: k as f64 * bin,
            min_line_to_floor: ratio,
            relative_power: mean[k] / strongest,
        };
        if mean[k] * MAX_BELOW_STRONGEST >= strongest {
            lines.push(line);
        } else {
            weak.push(line);
        }
    }
    let coarse: Vec<f64> = lines.iter().map(|l| l.freq_hz).collect();
    for (l, f) in lines.iter_mut().zip(refine(y, dt, &coarse, bin)) {
        l.freq_hz = f;
    }
    Some(LineSearch {
        lines,
        weak,
        windows: WINDOWS,
        resolution_hz: bin,
        lowest_hz: FIRST_BIN as f64 * bin,
        best_miss: best_miss
            .filter(|_| found.is_empty())
            .map(|(k, r)| (k as f64 * bin, r)),
    })
}

/// `v` minus its least-squares straight line.
fn detrend(v: &[f64]) -> Vec<f64> {
    let n = v.len() as f64;
    let mx = (n - 1.0) / 2.0;
    let my = v.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, &y) in v.iter().enumerate() {
        let dx = i as f64 - mx;
        sxy += dx * (y - my);
        sxx += dx * dx;
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    v.iter()
        .enumerate()
        .map(|(i, &y)| y - my - slope * (i as f64 - mx))
        .collect()
}

/// Refines `coarse` frequencies (Hz, each within half a window bin `bin` of a line) on
/// the whole record: a grid search of the Hann-windowed DTFT, then passes that re-tune
/// each line with the others subtracted (leakage cancelled) to the frequency where one
/// sinusoid plus offset and drift explains the most energy, the least-squares (maximum
/// likelihood, in white noise) estimate.
fn refine(y: &[f64], dt: f64, coarse: &[f64], bin: f64) -> Vec<f64> {
    let n = y.len();
    let mean = y.iter().sum::<f64>() / n as f64;
    let centred: Vec<f64> = y.iter().map(|v| v - mean).collect();
    let hann: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * (i as f64 + 0.5) / n as f64).cos())
        .collect();
    let dtft = |v: &[f64], f: f64| {
        let step = Complex::from_polar(1.0, -2.0 * PI * f * dt);
        let (mut e, mut acc) = (Complex::new(1.0, 0.0), Complex::new(0.0, 0.0));
        for (&v, &h) in v.iter().zip(&hann) {
            acc += e * (v * h);
            e *= step;
        }
        acc.norm()
    };
    let fine = 1.0 / (n as f64 * dt); // the whole record's resolution (Hz)
    let mut lines: Vec<f64> = coarse
        .iter()
        .map(|&f| {
            let steps = (2.0 * bin / (0.25 * fine)).ceil() as usize;
            (0..=steps)
                .map(|i| f - bin + i as f64 * 2.0 * bin / steps as f64)
                .map(|g| (g, dtft(&centred, g)))
                .fold((f, f64::MIN), |a, b| if b.1 > a.1 { b } else { a })
                .0
        })
        .collect();
    let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
    for _ in 0..2 {
        let amps = &line_amplitudes(&t, &[&centred], &lines)[0];
        if amps.iter().any(|c| !c.re.is_finite()) {
            break;
        }
        let waves: Vec<Vec<f64>> = lines
            .iter()
            .zip(amps)
            .map(|(f, c)| {
                t.iter()
                    .map(|&tt| (c * Complex::from_polar(1.0, 2.0 * PI * f * tt)).re)
                    .collect()
            })
            .collect();
        let total: Vec<f64> = (0..n).map(|i| waves.iter().map(|w| w[i]).sum()).collect();
        for k in 0..lines.len() {
            let clean: Vec<f64> = (0..n)
                .map(|i| centred[i] - total[i] + waves[k][i])
                .collect();
            let f = lines[k];
            lines[k] = golden_max(
                |f| explained(&clean, dt, f),
                f - 0.5 * fine,
                f + 0.5 * fine,
                fine * 1e-6,
            );
        }
    }
    lines
}

/// Energy of `y` (sampled every `dt` s) explained by a least-squares fit of an offset, a
/// drift and one sinusoid of frequency `f` (Hz); the sinusoid by rotation, not `sin_cos`
/// per sample.
fn explained(y: &[f64], dt: f64, f: f64) -> f64 {
    let n = y.len();
    let half = 0.5 * (n as f64 - 1.0).max(1.0);
    let (sd, cd) = (2.0 * PI * f * dt).sin_cos();
    let (mut c, mut s) = (1.0, 0.0);
    // Sums over samples of products of the basis [1, x, cos, sin] and of each with y.
    let (mut s1, mut sx, mut sxx, mut sc, mut ss, mut sxc, mut sxs) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut scc, mut scs, mut sss, mut sy, mut sxy, mut scy, mut ssy) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, &v) in y.iter().enumerate() {
        let x = (i as f64 - half) / half;
        s1 += 1.0;
        sx += x;
        sxx += x * x;
        sc += c;
        ss += s;
        sxc += x * c;
        sxs += x * s;
        scc += c * c;
        scs += c * s;
        sss += s * s;
        sy += v;
        sxy += x * v;
        scy += c * v;
        ssy += s * v;
        (c, s) = (c * cd - s * sd, s * cd + c * sd);
    }
    let g = [
        s1, sx, sc, ss, //
        sx, sxx, sxc, sxs, //
        sc, sxc, scc, scs, //
        ss, sxs, scs, sss,
    ];
    let b = [sy, sxy, scy, ssy];
    match cholesky(&g, 4) {
        Some(l) => {
            let x = cholesky_solve(&l, 4, &b);
            x.iter().zip(&b).map(|(x, b)| x * b).sum()
        }
        None => 0.0,
    }
}

fn golden_max(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, tol: f64) -> f64 {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..100 {
        if (b - a).abs() < tol {
            break;
        }
        if fc > fd {
            b = d;
            (d, fd) = (c, fc);
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            (c, fc) = (d, fd);
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}
