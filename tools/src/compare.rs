//! `hil compare`: a run with the real load (A, the reference) against a run with the
//! emulated load (B) under the same stimulus (fidelity by speed error, docs/experiment.md).

use std::collections::HashMap;
use std::path::PathBuf;

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use serde::Serialize;

use crate::error::ToolError;
use crate::plot::{self, Panel, Series};
use crate::trace::{self, Trace};

/// How one signal of B compares with the same signal of A.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SignalComparison {
    /// Number of sample pairs where both values are finite.
    pub samples: usize,
    /// Range of the reference, max − min of A (signal unit).
    pub range: f64,
    /// RMS of B − A (signal unit).
    pub rms_error: f64,
    /// Largest |B − A| (signal unit).
    pub max_error: f64,
    /// RMS error in % of the reference range (NaN when the range is 0).
    pub rms_error_pct: f64,
    /// Max error in % of the reference range (NaN when the range is 0).
    pub max_error_pct: f64,
    /// Pearson correlation coefficient of A and B (NaN when either is constant).
    pub correlation: f64,
    /// Delay of B behind A (s), from the cross-correlation peak refined by a parabola;
    /// positive when B lags.
    pub delay_s: f64,
}

/// Compares `b` with the reference `a`, both sampled every `dt` seconds; the delay is
/// searched within ± a quarter of the record.
pub fn compare_signals(a: &[f64], b: &[f64], dt: f64) -> SignalComparison {
    compare_signals_within(a, b, dt, None)
}

/// [`compare_signals`] with the delay search bounded to ± `max_delay_s` seconds (and
/// always to ± a quarter of the record).
pub fn compare_signals_within(
    a: &[f64],
    b: &[f64],
    dt: f64,
    max_delay_s: Option<f64>,
) -> SignalComparison {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let pairs: Vec<(f64, f64)> = a
        .iter()
        .zip(b)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(&x, &y)| (x, y))
        .collect();
    let samples = pairs.len();
    let (lo, hi) = a
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let range = if hi >= lo { hi - lo } else { f64::NAN };
    let (mut sq, mut max_error) = (0.0, 0.0f64);
    for &(x, y) in &pairs {
        sq += (y - x) * (y - x);
        max_error = max_error.max((y - x).abs());
    }
    let rms_error = if samples > 0 {
        (sq / samples as f64).sqrt()
    } else {
        f64::NAN
    };
    if samples == 0 {
        max_error = f64::NAN;
    }
    let pct = |e: f64| {
        if range > 0.0 {
            100.0 * e / range
        } else {
            f64::NAN
        }
    };
    SignalComparison {
        samples,
        range,
        rms_error,
        max_error,
        rms_error_pct: pct(rms_error),
        max_error_pct: pct(max_error),
        correlation: correlation(&pairs),
        delay_s: delay_samples(a, b, max_delay_s.map(|d| d / dt)) * dt,
    }
}

fn correlation(pairs: &[(f64, f64)]) -> f64 {
    let n = pairs.len() as f64;
    if pairs.len() < 2 {
        return f64::NAN;
    }
    let ma = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let mb = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for &(x, y) in pairs {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa == 0.0 || sbb == 0.0 {
        return f64::NAN;
    }
    (sab / (saa * sbb).sqrt()).clamp(-1.0, 1.0)
}

/// Mean-removed copy with NaN replaced by 0 (the mean).
fn centred(v: &[f64]) -> Vec<f64> {
    let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    let mean = if finite.is_empty() {
        0.0
    } else {
        finite.iter().sum::<f64>() / finite.len() as f64
    };
    v.iter()
        .map(|&x| if x.is_finite() { x - mean } else { 0.0 })
        .collect()
}

/// Cross-correlation at lag `k` over the overlap of `x` and `y` shifted by `k`, with a
/// Hann taper over that overlap (so whole periods need not fit) and normalised by the
/// taper's sum: r(k) = Σ w_i x_i y_{i+k} / Σ w_i. Symmetric: r_xx(k) = r_xx(−k) exactly.
fn tapered_xcorr(x: &[f64], y: &[f64], k: isize) -> f64 {
    let n = x.len() as isize;
    let (start, end) = (0.max(-k), n.min(n - k));
    let len = end - start;
    if len <= 0 {
        return 0.0;
    }
    let (mut s, mut ws) = (0.0, 0.0);
    for j in 0..len {
        let w = 0.5 - 0.5 * (2.0 * std::f64::consts::PI * (j as f64 + 0.5) / len as f64).cos();
        let i = start + j;
        s += w * x[i as usize] * y[(i + k) as usize];
        ws += w;
    }
    s / ws
}

/// Delay of `b` behind `a` in samples (fractional), searched within ± `max_lag` samples
/// and ± n/4; 0 when the signals carry no variation.
///
/// The integer lag comes from the biased cross-correlation by FFT (which prefers the
/// smallest lag of a periodic signal); it is then refined on the tapered correlation by
/// hill climbing and a parabola through the peak and its two neighbours.
fn delay_samples(a: &[f64], b: &[f64], max_lag: Option<f64>) -> f64 {
    let n = a.len();
    if n < 4 {
        return 0.0;
    }
    let (x, y) = (centred(a), centred(b));
    let quarter = n / 4;
    let lag = match max_lag {
        Some(l) if l.is_finite() && l >= 1.0 => (l.ceil() as usize).min(quarter),
        Some(_) => 1,
        None => quarter,
    }
    .max(1);
    let m = (n + lag + 1).next_power_of_two();
    let mut planner = FftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(m);
    let inv = planner.plan_fft_inverse(m);
    let pad = |v: &[f64]| {
        let mut buf: Vec<Complex<f64>> = v.iter().map(|&r| Complex::new(r, 0.0)).collect();
        buf.resize(m, Complex::new(0.0, 0.0));
        buf
    };
    let (mut fx, mut fy) = (pad(&x), pad(&y));
    fwd.process(&mut fx);
    fwd.process(&mut fy);
    let mut r: Vec<Complex<f64>> = fx.iter().zip(&fy).map(|(p, q)| p.conj() * q).collect();
    inv.process(&mut r);
    let lag = lag as isize;
    let biased = |k: isize| {
        r[if k >= 0 {
            k as usize
        } else {
            (m as isize + k) as usize
        }]
        .re
    };
    let mut best = 0isize;
    for k in -lag..=lag {
        if biased(k) > biased(best) {
            best = k;
        }
    }
    if biased(best) <= 0.0 {
        return 0.0;
    }
    let rt = |k: isize| tapered_xcorr(&x, &y, k);
    let (mut rm, mut r0, mut rp) = (rt(best - 1), rt(best), rt(best + 1));
    for _ in 0..8 {
        if rp > r0 && best + 1 < lag {
            best += 1;
            (rm, r0, rp) = (r0, rp, rt(best + 1));
        } else if rm > r0 && best - 1 > -lag {
            best -= 1;
            (rm, r0, rp) = (rt(best - 1), rm, r0);
        } else {
            break;
        }
    }
    if best.abs() >= lag {
        return best as f64;
    }
    let den = rm - 2.0 * r0 + rp;
    let frac = if den < 0.0 {
        (0.5 * (rm - rp) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    best as f64 + frac
}

/// One compared signal, named.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NamedComparison {
    /// Column name.
    pub name: String,
    /// The numbers.
    #[serde(flatten)]
    pub comparison: SignalComparison,
}

/// The result of comparing two traces.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// The reference trace (real load).
    pub reference: String,
    /// The compared trace (emulated load).
    pub emulated: String,
    /// What rows were matched on: `cycle` or `t`.
    pub aligned_by: String,
    /// Number of rows present in both traces.
    pub aligned_rows: usize,
    /// Sample period of the reference (s).
    pub dt_s: f64,
    /// Per-signal results, in the order asked.
    pub signals: Vec<NamedComparison>,
}

/// Rows of two traces matched up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Alignment {
    /// Row pairs (index in A, index in B), in A's order.
    pub pairs: Vec<(usize, usize)>,
    /// What rows were matched on: `cycle` or `t`.
    pub by: &'static str,
}

/// Matches rows of A and B with the same `cycle` (or, lacking it, the same `t` to within
/// half a sample).
pub fn align(a: &Trace, b: &Trace) -> Result<Alignment, ToolError> {
    let (ka, kb, by): (Vec<i64>, Vec<i64>, &str) = match (a.cycle(), b.cycle()) {
        (Some(ca), Some(cb)) => (
            ca.iter().map(|&c| c.round() as i64).collect(),
            cb.iter().map(|&c| c.round() as i64).collect(),
            trace::CYCLE,
        ),
        _ => {
            let dt = a.dt()?;
            let key = |t: &[f64]| t.iter().map(|&v| (v / dt).round() as i64).collect();
            (key(a.time()?), key(b.time()?), trace::TIME)
        }
    };
    let index: HashMap<i64, usize> = kb.iter().enumerate().map(|(i, &k)| (k, i)).collect();
    let pairs: Vec<(usize, usize)> = ka
        .iter()
        .enumerate()
        .filter_map(|(i, k)| index.get(k).map(|&j| (i, j)))
        .collect();
    if pairs.len() < Trace::MIN_ROWS {
        return Err(ToolError::Input(format!(
            "{}:1:1: only {} row(s) share a `{by}` value with {}; compare two recordings of the same cycles.",
            b.path().display(),
            pairs.len(),
            a.path().display()
        )));
    }
    Ok(Alignment { pairs, by })
}

/// The signals compared by default: the paper's six present in both traces, else every
/// signal column the two share.
pub fn default_signals(a: &Trace, b: &Trace) -> Vec<String> {
    let paper: Vec<String> = trace::PAPER_SIGNALS
        .iter()
        .filter(|s| a.col(s).is_some() && b.col(s).is_some())
        .map(|s| s.to_string())
        .collect();
    if !paper.is_empty() {
        return paper;
    }
    a.names()
        .iter()
        .filter(|n| !plot::is_bookkeeping(n) && b.col(n).is_some())
        .cloned()
        .collect()
}

/// Compares `signals` of `b` with those of the reference `a` (rows aligned by cycle).
pub fn compare_traces(
    a: &Trace,
    b: &Trace,
    signals: &[String],
    max_delay_s: Option<f64>,
) -> Result<Comparison, ToolError> {
    let dt = a.dt()?;
    let Alignment { pairs, by } = align(a, b)?;
    let mut out = Vec::new();
    for name in signals {
        let (ca, cb) = (a.require(name)?, b.require(name)?);
        let xa: Vec<f64> = pairs.iter().map(|&(i, _)| ca[i]).collect();
        let xb: Vec<f64> = pairs.iter().map(|&(_, j)| cb[j]).collect();
        out.push(NamedComparison {
            name: name.clone(),
            comparison: compare_signals_within(&xa, &xb, dt, max_delay_s),
        });
    }
    Ok(Comparison {
        reference: a.path().display().to_string(),
        emulated: b.path().display().to_string(),
        aligned_by: by.to_string(),
        aligned_rows: pairs.len(),
        dt_s: dt,
        signals: out,
    })
}

/// `hil compare`: judge an emulated-load run (B) against a real-load run (A).
#[derive(Debug, Clone, clap::Args)]
pub struct CompareArgs {
    /// Reference trace: the run with the real load (A).
    pub reference: PathBuf,
    /// Trace to judge: the run with the emulated load (B).
    pub emulated: PathBuf,
    /// Signal to compare (repeatable); default: the paper's six present in both traces.
    #[arg(long = "signal", short = 's', value_name = "NAME")]
    pub signals: Vec<String>,
    /// Write a plot of A and B overlaid, laid out like the paper's Figures 2 and 3
    /// (.png or .svg).
    #[arg(long, value_name = "PNG|SVG")]
    pub plot: Option<PathBuf>,
    /// Write the numbers as JSON.
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
    /// Largest delay searched (s); default: a quarter of the record.
    #[arg(long, value_name = "SECONDS")]
    pub max_delay: Option<f64>,
}

/// Runs `hil compare`: prints a table and writes the optional JSON and plot.
pub fn run(args: &CompareArgs) -> Result<(), ToolError> {
    if let Some(d) = args.max_delay
        && !(d.is_finite() && d > 0.0)
    {
        return Err(ToolError::Input(format!(
            "--max-delay {d} is not valid; give a positive number of seconds such as 0.05."
        )));
    }
    let a = Trace::read(&args.reference)?;
    let b = Trace::read(&args.emulated)?;
    let signals = if args.signals.is_empty() {
        default_signals(&a, &b)
    } else {
        args.signals.clone()
    };
    if signals.is_empty() {
        return Err(ToolError::Input(format!(
            "{}:1:1: the traces share no signal column; pass --signal NAME with a column both have.",
            b.path().display()
        )));
    }
    let cmp = compare_traces(&a, &b, &signals, args.max_delay)?;
    print!("{}", table(&cmp));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&cmp).map_err(|e| {
            ToolError::Runtime(format!("cannot encode the comparison as JSON ({e})."))
        })?;
        std::fs::write(path, text + "\n").map_err(|e| {
            ToolError::Runtime(format!(
                "{}: cannot write the JSON file ({e}).",
                path.display()
            ))
        })?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.plot {
        plot_comparison(path, &a, &b, &signals)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The human-readable table printed by `hil compare`.
pub fn table(cmp: &Comparison) -> String {
    let mut s = format!(
        "A (real): {}\nB (emulated): {}\n{} rows aligned by {}, dt = {} s\n\n",
        cmp.reference,
        cmp.emulated,
        cmp.aligned_rows,
        cmp.aligned_by,
        plot::sig(cmp.dt_s, 6)
    );
    s += &format!(
        "{:<22} {:>8} {:>12} {:>10} {:>10} {:>8} {:>12}\n",
        "signal", "samples", "range", "RMS err %", "max err %", "corr", "delay (s)"
    );
    for c in &cmp.signals {
        let v = &c.comparison;
        s += &format!(
            "{:<22} {:>8} {:>12.5} {:>10.3} {:>10.3} {:>8.4} {:>12.3e}\n",
            c.name, v.samples, v.range, v.rms_error_pct, v.max_error_pct, v.correlation, v.delay_s
        );
    }
    s
}

/// Draws A and B overlaid, one panel per signal; the paper's six go on a 3×2 grid with
/// the actuator on the left (td, td_tq, pdm) and the load side on the right (t1, t1_tq, Vdmf).
pub fn plot_comparison(
    path: &std::path::Path,
    a: &Trace,
    b: &Trace,
    signals: &[String],
) -> Result<(), ToolError> {
    let pairs = align(a, b)?.pairs;
    let t = a.time()?;
    let x: Vec<f64> = pairs.iter().map(|&(i, _)| t[i]).collect();
    let mut ordered: Vec<&String> = signals.iter().collect();
    let paper_rank = |s: &str| trace::PAPER_SIGNALS.iter().position(|p| *p == s);
    if signals.iter().all(|s| paper_rank(s).is_some()) {
        ordered.sort_by_key(|s| paper_rank(s));
    }
    let mut panels = Vec::new();
    for name in ordered {
        let (ca, cb) = (a.require(name)?, b.require(name)?);
        let ya: Vec<f64> = pairs.iter().map(|&(i, _)| ca[i]).collect();
        let yb: Vec<f64> = pairs.iter().map(|&(_, j)| cb[j]).collect();
        panels.push(Panel {
            title: name.clone(),
            x_label: "t (s)".into(),
            y_label: format!("{name}{}", plot::unit_suffix(name)),
            series: vec![
                Series::line("real (A)", &x, &ya),
                Series::line("emulated (B)", &x, &yb),
            ],
            ..Panel::default()
        });
    }
    let title = format!(
        "real (A) {}  vs  emulated (B) {}",
        a.path().display(),
        b.path().display()
    );
    let columns = if panels.len() > 1 { 2 } else { 1 };
    plot::draw_panels(path, &title, &panels, columns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::tests::assert_png;
    use crate::trace::tests::TempFile;
    use std::f64::consts::PI;

    fn sine(n: usize, dt: f64, f: f64, delay: f64) -> Vec<f64> {
        (0..n)
            .map(|k| (2.0 * PI * f * (k as f64 * dt - delay)).sin())
            .collect()
    }

    #[test]
    fn identical_signals() {
        let dt = 1e-3;
        let a: Vec<f64> = (0..5000)
            .map(|k| {
                let t = k as f64 * dt;
                (2.0 * PI * 3.0 * t).sin() + 0.4 * (2.0 * PI * 17.0 * t).cos()
            })
            .collect();
        let c = compare_signals(&a, &a, dt);
        assert_eq!(c.samples, 5000);
        assert_eq!(c.rms_error, 0.0);
        assert_eq!(c.max_error_pct, 0.0);
        assert!((c.correlation - 1.0).abs() < 1e-12, "{}", c.correlation);
        assert!(c.delay_s.abs() < 1e-12, "{}", c.delay_s);
    }

    #[test]
    fn known_delay_within_two_percent_of_a_sample() {
        let dt = 1e-3;
        // 20 Hz over 1 s: 50 samples per period, 20 whole periods.
        for &d_samples in &[3.3, -1.7, 0.25, 12.0] {
            let a = sine(1000, dt, 20.0, 0.0);
            let b = sine(1000, dt, 20.0, d_samples * dt);
            let c = compare_signals(&a, &b, dt);
            let err = (c.delay_s / dt - d_samples).abs();
            assert!(
                err < 0.02,
                "delay {d_samples}: got {} samples",
                c.delay_s / dt
            );
        }
        // A few periods that do not fit the record, and a multisine.
        for &d_samples in &[3.3, -0.4] {
            let a = sine(1300, dt, 3.7, 0.0);
            let b = sine(1300, dt, 3.7, d_samples * dt);
            let got = compare_signals(&a, &b, dt).delay_s / dt;
            assert!(
                (got - d_samples).abs() < 0.02,
                "3.7 Hz, {d_samples}: got {got}"
            );
            let ms = |d: f64| -> Vec<f64> {
                (0..3000)
                    .map(|k| {
                        let t = k as f64 * dt - d;
                        (1..=12)
                            .map(|h| (2.0 * PI * 1.3 * h as f64 * t + h as f64).sin())
                            .sum()
                    })
                    .collect()
            };
            let got = compare_signals(&ms(0.0), &ms(d_samples * dt), dt).delay_s / dt;
            assert!(
                (got - d_samples).abs() < 0.02,
                "multisine, {d_samples}: got {got}"
            );
        }
        // Bounded search: a 3.3-sample delay is still found with a 10 ms window.
        let a = sine(1000, dt, 20.0, 0.0);
        let b = sine(1000, dt, 20.0, 3.3 * dt);
        let c = compare_signals_within(&a, &b, dt, Some(0.01));
        assert!((c.delay_s / dt - 3.3).abs() < 0.02);
    }

    #[test]
    fn known_offset_gives_known_rms_pct() {
        let dt = 1e-3;
        let a = sine(2000, dt, 5.0, 0.0); // range 2 (±1)
        let b: Vec<f64> = a.iter().map(|v| v + 0.05).collect();
        let c = compare_signals(&a, &b, dt);
        assert!((c.range - 2.0).abs() < 1e-9);
        assert!((c.rms_error_pct - 2.5).abs() < 1e-9, "{}", c.rms_error_pct);
        assert!((c.max_error_pct - 2.5).abs() < 1e-9);
        assert!((c.correlation - 1.0).abs() < 1e-12);
        assert!(c.delay_s.abs() < 1e-9);
    }

    #[test]
    fn nan_pairs_are_skipped() {
        let dt = 1e-3;
        let a = sine(1000, dt, 5.0, 0.0);
        let mut b = a.clone();
        b[10] = f64::NAN;
        let c = compare_signals(&a, &b, dt);
        assert_eq!(c.samples, 999);
        assert_eq!(c.rms_error, 0.0);
    }

    fn write_trace(name: &str, rows: std::ops::Range<usize>, delay: f64, offset: f64) -> TempFile {
        let dt = 1e-3;
        let mut s = String::from("# synthetic\ncycle,t,td,td_tq,pdm,Vdmf,t1,t1_tq,flags.miss\n");
        for k in rows {
            let t = k as f64 * dt;
            let w = (2.0 * PI * 4.0 * t).sin();
            let v = 10.0 * (2.0 * PI * 4.0 * (t - delay)).sin() + offset;
            s += &format!(
                "{k},{t},{w},{},{},{v},{},{},0\n",
                0.0373 * w,
                -(2.0 * PI * 4.0 * t).cos(),
                -0.5 * w,
                -0.5 * 0.0373 * w
            );
        }
        TempFile::with(name, &s)
    }

    #[test]
    fn run_writes_json_and_png_and_aligns_by_cycle() {
        let a = write_trace("a.csv", 0..2000, 0.0, 0.0);
        // B starts 100 cycles later; aligned by cycle it is 4 ms late with an offset.
        let b = write_trace("b.csv", 100..2000, 0.004, 0.2);
        let json = TempFile::new("cmp.json");
        let png = TempFile::new("cmp.png");
        let args = CompareArgs {
            reference: a.0.clone(),
            emulated: b.0.clone(),
            signals: vec![],
            plot: Some(png.0.clone()),
            json: Some(json.0.clone()),
            max_delay: Some(0.05),
        };
        run(&args).unwrap();
        assert_png(&png.0);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json.0).unwrap()).unwrap();
        assert_eq!(v["aligned_rows"], 1900);
        let sigs = v["signals"].as_array().unwrap();
        assert_eq!(sigs.len(), 6);
        let vd = sigs.iter().find(|s| s["name"] == "Vdmf").unwrap();
        assert!(
            (vd["delay_s"].as_f64().unwrap() - 0.004).abs() < 2e-5,
            "{vd}"
        );
        assert!(vd["rms_error_pct"].as_f64().unwrap() > 1.0);
        let td = sigs.iter().find(|s| s["name"] == "td").unwrap();
        assert_eq!(td["rms_error"].as_f64().unwrap(), 0.0);
    }

    #[test]
    fn run_reports_bad_input() {
        let a = write_trace("a2.csv", 0..100, 0.0, 0.0);
        let bad = TempFile::with("bad.csv", "cycle,t,Vdmf\n0,0,1\n1,0.001,x\n");
        let mut args = CompareArgs {
            reference: a.0.clone(),
            emulated: bad.0.clone(),
            signals: vec![],
            plot: None,
            json: None,
            max_delay: None,
        };
        let e = run(&args).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains(":3:3:"), "{e}");
        args.emulated = a.0.clone();
        args.signals = vec!["rig.sensors.omega1".into()];
        let e = run(&args).unwrap_err();
        assert!(e.to_string().contains("rig.sensors.omega1"), "{e}");
    }
}
