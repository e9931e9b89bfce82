//! `hil compare`: a run with the real load (A, the reference) against a run with the
//! emulated load (B) under the same stimulus (fidelity by speed error, docs/experiment.md).

use std::collections::HashMap;
use std::path::PathBuf;

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use serde::Serialize;

use crate::error::ToolError;
use crate::plot::{self, Panel, Series, sig};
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
    /// positive when B lags; NaN when either signal is constant.
    pub delay_s: f64,
    /// The value of A when it is constant over the record (its finite values), else `None`.
    #[serde(skip)]
    pub a_constant: Option<f64>,
    /// The value of B when it is constant over the record, else `None`.
    #[serde(skip)]
    pub b_constant: Option<f64>,
}

impl SignalComparison {
    /// Why some of the numbers are NaN (a constant signal), or `None` when none is;
    /// `unit` is the signal's unit, for the value of a constant.
    pub fn note(&self, unit: &str) -> Option<String> {
        let constant = |v: f64| {
            if unit.is_empty() {
                sig(v, 6)
            } else {
                format!("{} {unit}", sig(v, 6))
            }
        };
        let (a, b) = (self.a_constant, self.b_constant);
        match (a, b) {
            (Some(x), Some(y)) if x == 0.0 && y == 0.0 => Some(
                "constant zero in both traces: no range to scale by, nothing to correlate or delay"
                    .into(),
            ),
            (Some(x), Some(y)) => Some(format!(
                "constant in both traces (A {}, B {}): no range to scale by, nothing to correlate or delay",
                constant(x),
                constant(y)
            )),
            (Some(x), None) => Some(format!(
                "constant ({}) in A, the reference: no range to scale the error by (the RMS error is in the signal's unit); correlation and delay need variation in both",
                constant(x)
            )),
            (None, Some(y)) => Some(format!(
                "constant ({}) in B: correlation and delay need variation in both",
                constant(y)
            )),
            (None, None) if self.samples == 0 => {
                Some("no sample pair where both values are finite".into())
            }
            (None, None) => None,
        }
    }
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
    let (a_constant, b_constant) = (constant(a), constant(b));
    let delay_s = if a_constant.is_some() || b_constant.is_some() || samples == 0 {
        f64::NAN
    } else {
        delay_samples(a, b, max_delay_s.map(|d| d / dt)) * dt
    };
    SignalComparison {
        samples,
        range,
        rms_error,
        max_error,
        rms_error_pct: pct(rms_error),
        max_error_pct: pct(max_error),
        correlation: correlation(&pairs),
        delay_s,
        a_constant,
        b_constant,
    }
}

/// The value of `v` when all its finite values are equal (and there is one), else `None`.
fn constant(v: &[f64]) -> Option<f64> {
    let mut finite = v.iter().copied().filter(|x| x.is_finite());
    let first = finite.next()?;
    finite.all(|x| x == first).then_some(first + 0.0)
}

/// Delay reported in JSON: `delay_s` rounded to a hundredth of the sample period `dt` (the
/// estimate's accuracy on clean signals, tested below), and that many samples.
fn reported_delay(delay_s: f64, dt: f64) -> (f64, f64) {
    if !delay_s.is_finite() {
        return (f64::NAN, f64::NAN);
    }
    let hundredths = (delay_s / dt * 100.0).round() + 0.0;
    // Divide by a whole rate when there is one, so that 4 ms prints as 0.004.
    let rate = 1.0 / dt;
    let s = if (rate - rate.round()).abs() < 1e-9 * rate {
        hundredths / (100.0 * rate.round())
    } else {
        hundredths * dt / 100.0
    };
    (s, hundredths / 100.0)
}

/// `delay_s` rounded to whole samples of `dt`, with the decimals of `dt` (`0.004`, `0`).
pub fn delay_to_sample(delay_s: f64, dt: f64) -> String {
    if !delay_s.is_finite() {
        return "—".into();
    }
    let samples = (delay_s / dt).round() + 0.0;
    let decimals = (-dt.log10() - 1e-9).ceil().max(0.0) as usize;
    let s = format!("{:.decimals$}", samples * dt);
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" { "0".into() } else { s }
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

/// One compared signal, named, with its unit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NamedComparison {
    /// Column name.
    pub name: String,
    /// Its unit (from the traces' sidecars, else the paper's preset; empty when unknown).
    pub unit: String,
    /// The numbers; `delay_s` rounded to a hundredth of the sample period.
    #[serde(flatten)]
    pub comparison: SignalComparison,
    /// The delay in samples of the reference's sample period (hundredths).
    pub delay_samples: f64,
    /// Why some numbers are NaN (written as `null` in JSON), e.g. a constant-zero column.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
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

/// The unit of `name` in both traces: an input error when their sidecars disagree.
pub fn common_unit(a: &Trace, b: &Trace, name: &str) -> Result<String, ToolError> {
    match (a.unit(name), b.unit(name)) {
        (Some(ua), Some(ub)) if ua != ub => Err(ToolError::Input(format!(
            "{}:{}:{}: `{name}` is in `{ub}` here but in `{ua}` in the reference {}; compare columns that hold the same quantity.",
            b.path().display(),
            b.header_line(),
            b.column_number(name),
            a.path().display()
        ))),
        (ua, ub) => Ok(ua.or(ub).unwrap_or("").to_string()),
    }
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
        let unit = common_unit(a, b, name)?;
        let xa: Vec<f64> = pairs.iter().map(|&(i, _)| ca[i]).collect();
        let xb: Vec<f64> = pairs.iter().map(|&(_, j)| cb[j]).collect();
        let mut comparison = compare_signals_within(&xa, &xb, dt, max_delay_s);
        let (delay_s, delay_samples) = reported_delay(comparison.delay_s, dt);
        comparison.delay_s = delay_s;
        out.push(NamedComparison {
            name: name.clone(),
            note: comparison.note(&unit),
            unit,
            comparison,
            delay_samples,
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
        plot_comparison(path, &a, &b, &cmp)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The human-readable table printed by `hil compare`: one row per signal with its unit,
/// `—` where a number is undefined, and notes that say why.
pub fn table(cmp: &Comparison) -> String {
    let mut s = format!(
        "A (real): {}\nB (emulated): {}\n{} rows aligned by {}, dt = {} s\n\n",
        cmp.reference,
        cmp.emulated,
        cmp.aligned_rows,
        cmp.aligned_by,
        sig(cmp.dt_s, 6)
    );
    let num = |v: f64, digits: usize| {
        if v.is_finite() {
            sig(v, digits)
        } else {
            "—".to_string()
        }
    };
    let width = cmp
        .signals
        .iter()
        .map(|c| c.name.chars().count())
        .max()
        .unwrap_or(0)
        .max(6);
    s += &format!(
        "{:<width$} {:<6} {:>7} {:>11} {:>11} {:>9} {:>9} {:>7} {:>9}\n",
        "signal",
        "unit",
        "samples",
        "range",
        "RMS err",
        "RMS err %",
        "max err %",
        "corr",
        "delay (s)"
    );
    let mut notes = Vec::new();
    for c in &cmp.signals {
        let v = &c.comparison;
        let unit = if c.unit.is_empty() { "-" } else { &c.unit };
        let pct = |p: f64| {
            if p.is_finite() {
                format!("{p:.3}")
            } else {
                "—".into()
            }
        };
        let corr = if v.correlation.is_finite() {
            format!("{:.4}", v.correlation)
        } else {
            "—".into()
        };
        s += &format!(
            "{:<width$} {:<6} {:>7} {:>11} {:>11} {:>9} {:>9} {:>7} {:>9}\n",
            c.name,
            unit,
            v.samples,
            num(v.range, 5),
            num(v.rms_error, 4),
            pct(v.rms_error_pct),
            pct(v.max_error_pct),
            corr,
            delay_to_sample(v.delay_s, cmp.dt_s),
        );
        if let Some(n) = &c.note {
            notes.push(format!("  {}: {n}.", c.name));
        }
    }
    s += &format!(
        "\nerrors are B − A; % of the range (max − min) of A; delay: of B behind A, to the nearest sample ({} s; the JSON has hundredths of a sample).\n",
        sig(cmp.dt_s, 6)
    );
    if !notes.is_empty() {
        s += "notes:\n";
        s += &notes.join("\n");
        s += "\n";
    }
    s
}

/// Draws A and B overlaid, one panel per signal with the error B − A under it on its own
/// scale; the paper's six go on a 3×2 grid with the actuator on the left (td, td_tq, pdm)
/// and the load side on the right (t1, t1_tq, Vdmf). A is drawn wide and pale under a
/// thin B, so that both show where they agree.
pub fn plot_comparison(
    path: &std::path::Path,
    a: &Trace,
    b: &Trace,
    cmp: &Comparison,
) -> Result<(), ToolError> {
    let pairs = align(a, b)?.pairs;
    let t = a.time()?;
    let x: Vec<f64> = pairs.iter().map(|&(i, _)| t[i]).collect();
    let mut ordered: Vec<&NamedComparison> = cmp.signals.iter().collect();
    let paper_rank = |s: &str| trace::PAPER_SIGNALS.iter().position(|p| *p == s);
    if ordered.iter().all(|c| paper_rank(&c.name).is_some()) {
        ordered.sort_by_key(|c| paper_rank(&c.name));
    }
    let mut panels = Vec::new();
    for c in ordered {
        let name = &c.name;
        let (ca, cb) = (a.require(name)?, b.require(name)?);
        let ya: Vec<f64> = pairs.iter().map(|&(i, _)| ca[i]).collect();
        let yb: Vec<f64> = pairs.iter().map(|&(_, j)| cb[j]).collect();
        let err: Vec<f64> = ya.iter().zip(&yb).map(|(p, q)| q - p).collect();
        let unit = if c.unit.is_empty() {
            String::new()
        } else {
            format!(" ({})", c.unit)
        };
        let v = &c.comparison;
        let how = if v.rms_error_pct.is_finite() {
            format!("RMS error {} % of range", sig(v.rms_error_pct, 3))
        } else if v.rms_error.is_finite() {
            format!("RMS error {} {}", sig(v.rms_error, 3), c.unit)
        } else {
            String::new()
        };
        let source = a.source(name).map_or(String::new(), |s| format!(" = {s}"));
        let title = if how.is_empty() {
            format!("{name}{source}")
        } else {
            format!("{name}{source}: {how}")
        };
        panels.push(Panel {
            title,
            x_label: "t (s)".into(),
            y_label: format!("{name}{unit}"),
            series: vec![
                Series::line("real (A)", &x, &ya).width(5).color(6),
                Series::line("emulated (B)", &x, &yb).width(1).color(1),
            ],
            residual: Some(Box::new(Panel {
                y_label: format!("B − A{unit}"),
                series: vec![Series::line("error B − A", &x, &err).width(1).color(2)],
                ..Panel::default()
            })),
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
        assert_eq!(vd["unit"], "rad/s");
        assert!(
            (vd["delay_samples"].as_f64().unwrap() - 4.0).abs() < 0.02,
            "{vd}"
        );
        let td = sigs.iter().find(|s| s["name"] == "td").unwrap();
        assert_eq!(td["rms_error"].as_f64().unwrap(), 0.0);
        assert_eq!(td["delay_s"].as_f64().unwrap(), 0.0);
        assert_eq!(td["unit"], "V");
    }

    #[test]
    fn delays_are_shown_to_the_sample_period() {
        let dt = 1e-3;
        // Bad: the raw estimate of identical signals is a rounding error (1.111e-17 s).
        assert_eq!(delay_to_sample(1.111e-17, dt), "0");
        assert_eq!(delay_to_sample(-2e-4, dt), "0");
        // Good: whole samples, with the decimals of dt.
        assert_eq!(delay_to_sample(0.0041, dt), "0.004");
        assert_eq!(delay_to_sample(-0.00102, dt), "-0.001");
        assert_eq!(delay_to_sample(0.25, 0.01), "0.25");
        assert_eq!(delay_to_sample(f64::NAN, dt), "—");
        // JSON: hundredths of a sample, printed as such.
        assert_eq!(reported_delay(1.111e-17, dt), (0.0, 0.0));
        assert_eq!(reported_delay(0.0033004, dt), (0.0033, 3.3));
        assert_eq!(reported_delay(-0.004, dt).0.to_string(), "-0.004");
    }

    /// Two traces with a zero column `z` in A (and in B when `b_zero`), a sine `s` in both.
    fn zero_column_traces(b_zero: bool) -> (Trace, Trace) {
        let dt = 1e-3;
        let s = sine(1000, dt, 5.0, 0.0);
        let t: Vec<f64> = (0..1000).map(|k| k as f64 * dt).collect();
        let z = vec![0.0; 1000];
        let zb = if b_zero {
            z.clone()
        } else {
            s.iter().map(|v| 0.1 * v).collect()
        };
        let mk = |name: &str, z: Vec<f64>| {
            Trace::from_columns(
                name,
                vec![
                    ("t".into(), t.clone()),
                    ("z".into(), z),
                    ("s".into(), s.clone()),
                ],
            )
            .unwrap()
            .with_units(&[("t", "s"), ("z", "A"), ("s", "rad/s")])
        };
        (mk("a.csv", z.clone()), mk("b.csv", zb))
    }

    #[test]
    fn constant_columns_are_explained_not_shown_as_nan() {
        let signals = ["z".to_string(), "s".to_string()];
        // Zero in A only: no range to scale by, but an RMS error in A.
        let (a, b) = zero_column_traces(false);
        let cmp = compare_traces(&a, &b, &signals, None).unwrap();
        let z = &cmp.signals[0];
        assert!(z.comparison.rms_error_pct.is_nan());
        assert!(
            (z.comparison.rms_error - 0.1 / 2f64.sqrt()).abs() < 1e-3,
            "{z:?}"
        );
        let note = z.note.as_deref().unwrap();
        assert!(note.starts_with("constant (0 A) in A"), "{note}");
        assert!(cmp.signals[1].note.is_none());
        let text = table(&cmp);
        assert!(!text.contains("NaN"), "{text}");
        assert!(text.contains("z: constant (0 A) in A"), "{text}");
        let row = text.lines().find(|l| l.starts_with("z ")).unwrap();
        assert!(row.contains(" A ") && row.contains('—'), "{row}");
        let json: serde_json::Value = serde_json::to_value(&cmp).unwrap();
        assert!(json["signals"][0]["rms_error_pct"].is_null());
        assert_eq!(json["signals"][0]["unit"], "A");
        assert_eq!(json["signals"][1]["unit"], "rad/s");
        assert!(json["signals"][1].get("note").is_none());
        // Zero in both.
        let (a, b) = zero_column_traces(true);
        let cmp = compare_traces(&a, &b, &signals, None).unwrap();
        let note = cmp.signals[0].note.as_deref().unwrap();
        assert!(note.starts_with("constant zero in both traces"), "{note}");
    }

    #[test]
    fn units_must_agree_between_the_traces() {
        let (a, _) = zero_column_traces(false);
        let t: Vec<f64> = (0..1000).map(|k| k as f64 * 1e-3).collect();
        let b = Trace::from_columns(
            "b.csv",
            vec![("t".into(), t.clone()), ("s".into(), t.clone())],
        )
        .unwrap()
        .with_units(&[("t", "s"), ("s", "rad")]);
        let e = compare_traces(&a, &b, &["s".to_string()], None).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(
            e.to_string()
                .contains("`s` is in `rad` here but in `rad/s`"),
            "{e}"
        );
        let b = b.with_units(&[("t", "s"), ("s", "rad/s")]);
        assert!(compare_traces(&a, &b, &["s".to_string()], None).is_ok());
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
