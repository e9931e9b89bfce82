//! The emulated impedance the actuator sees beyond its own rotor (DESIGN §1, fidelity):
//! `Z(jω) = (T₁ − (J₁·jω + B₁)·Ω)/Ω` from a multisine run, with `T₁ = Kt·i₁` the actuator
//! torque and `Ω` the shaft speed, against the target load `J_L·jω + B_L`.
//!
//! Each excited line is measured by a joint least-squares fit of all lines plus an offset
//! and a linear drift over the whole record (after the settling part is dropped): exact for
//! steady-state sinusoids whatever the record length, unlike an FFT bin.

use std::f64::consts::PI;
use std::path::PathBuf;

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use serde::Serialize;

use crate::error::ToolError;
use crate::plot::{self, Legend, Panel, Series, sig};
use crate::trace::Trace;

/// The measured impedance at one excited frequency.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImpedancePoint {
    /// Excited frequency (Hz).
    pub freq_hz: f64,
    /// Real part of Z: the emulated damping (N·m·s/rad).
    pub re: f64,
    /// Imaginary part of Z (N·m·s/rad); J_L·ω for a pure inertia.
    pub im: f64,
    /// |Z| (N·m·s/rad).
    pub magnitude: f64,
    /// ∠Z (degrees).
    pub phase_deg: f64,
    /// Amplitude of the torque line (N·m).
    pub torque_amplitude: f64,
    /// Amplitude of the speed line (rad/s).
    pub speed_amplitude: f64,
}

/// How one measured point compares with the target `J_L·jω + B_L`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FidelityPoint {
    /// Frequency (Hz).
    pub freq_hz: f64,
    /// |Z_target| (N·m·s/rad).
    pub target_magnitude: f64,
    /// ∠Z_target (degrees).
    pub target_phase_deg: f64,
    /// 100·(|Z| − |Z_target|)/|Z_target| (%).
    pub magnitude_error_pct: f64,
    /// ∠Z − ∠Z_target wrapped to (−180, 180] (degrees).
    pub phase_error_deg: f64,
    /// True when both errors are within the limits.
    pub within: bool,
}

/// Fidelity of an emulated impedance: per-point errors and the bandwidth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImpedanceFidelity {
    /// Target inertia J_L (kg·m²).
    pub jl: f64,
    /// Target damping B_L (N·m·s/rad).
    pub bl: f64,
    /// Magnitude error limit (%).
    pub max_magnitude_error_pct: f64,
    /// Phase error limit (degrees).
    pub max_phase_error_deg: f64,
    /// Per-point errors, by increasing frequency.
    pub points: Vec<FidelityPoint>,
    /// Highest frequency (Hz) below the first point outside the limits; the top of the
    /// band when every point is within, 0 when the lowest already fails.
    pub bandwidth_hz: f64,
    /// Frequency (Hz) of the first point outside the limits, if any.
    pub first_failure_hz: Option<f64>,
    /// Least-squares inertia Σω·Im Z / Σω² of the points within the bandwidth (of all
    /// points when none is) (kg·m²).
    pub fitted_jl: f64,
    /// Mean real part of the same points (N·m·s/rad).
    pub fitted_bl: f64,
}

/// Complex amplitudes `C_k` (so that `y ≈ Re(C_k e^{jω_k t})`) of the lines `freqs_hz` in
/// each of `signals`, from one least-squares fit with an offset and a linear drift.
pub fn line_amplitudes(t: &[f64], signals: &[&[f64]], freqs_hz: &[f64]) -> Vec<Vec<Complex<f64>>> {
    let n = t.len();
    let p = 2 + 2 * freqs_hz.len();
    if n == 0 {
        return vec![vec![Complex::new(f64::NAN, f64::NAN); freqs_hz.len()]; signals.len()];
    }
    let (t0, t1) = (t[0], t[n - 1]);
    let (mid, half) = (0.5 * (t0 + t1), (0.5 * (t1 - t0)).max(f64::MIN_POSITIVE));
    let w: Vec<f64> = freqs_hz.iter().map(|f| 2.0 * PI * f).collect();
    let mut gram = vec![0.0; p * p];
    let mut rhs = vec![vec![0.0; p]; signals.len()];
    let mut basis = vec![0.0; p];
    for i in 0..n {
        let tt = t[i] - t0;
        basis[0] = 1.0;
        basis[1] = (t[i] - mid) / half;
        for (k, wk) in w.iter().enumerate() {
            let (s, c) = (wk * tt).sin_cos();
            basis[2 + 2 * k] = c;
            basis[3 + 2 * k] = s;
        }
        for r in 0..p {
            let br = basis[r];
            for c in r..p {
                gram[r * p + c] += br * basis[c];
            }
        }
        for (acc, y) in rhs.iter_mut().zip(signals) {
            for r in 0..p {
                acc[r] += basis[r] * y[i];
            }
        }
    }
    for r in 0..p {
        for c in 0..r {
            gram[r * p + c] = gram[c * p + r];
        }
    }
    let Some(chol) = cholesky(&gram, p) else {
        return vec![vec![Complex::new(f64::NAN, f64::NAN); freqs_hz.len()]; signals.len()];
    };
    rhs.iter()
        .map(|b| {
            let x = cholesky_solve(&chol, p, b);
            (0..freqs_hz.len())
                .map(|k| {
                    // a cos(ω(t − t0)) + b sin(ω(t − t0)) = Re((a − jb) e^{jω(t − t0)}),
                    // referred to t = 0.
                    let c = Complex::new(x[2 + 2 * k], -x[3 + 2 * k]);
                    c * Complex::from_polar(1.0, -w[k] * t0)
                })
                .collect()
        })
        .collect()
}

fn cholesky(a: &[f64], p: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; p * p];
    for i in 0..p {
        for j in 0..=i {
            let s: f64 = a[i * p + j] - (0..j).map(|k| l[i * p + k] * l[j * p + k]).sum::<f64>();
            if i == j {
                if s.is_nan() || s <= 0.0 || s.is_infinite() {
                    return None;
                }
                l[i * p + i] = s.sqrt();
            } else {
                l[i * p + j] = s / l[j * p + j];
            }
        }
    }
    Some(l)
}

fn cholesky_solve(l: &[f64], p: usize, b: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; p];
    for i in 0..p {
        y[i] = (b[i] - (0..i).map(|k| l[i * p + k] * y[k]).sum::<f64>()) / l[i * p + i];
    }
    let mut x = vec![0.0; p];
    for i in (0..p).rev() {
        x[i] = (y[i] - (i + 1..p).map(|k| l[k * p + i] * x[k]).sum::<f64>()) / l[i * p + i];
    }
    x
}

/// The emulated impedance `Z = T/Ω − (J₁·jω + B₁)` at each frequency `freqs_hz` (Hz), from
/// samples of time `t` (s), actuator torque (N·m) and speed (rad/s); `j1` (kg·m²) and `b1`
/// (N·m·s/rad) are the actuator's own rotor. Use the settled part of the record only.
pub fn impedance(
    t: &[f64],
    torque: &[f64],
    speed: &[f64],
    freqs_hz: &[f64],
    j1: f64,
    b1: f64,
) -> Vec<ImpedancePoint> {
    let amps = line_amplitudes(t, &[torque, speed], freqs_hz);
    freqs_hz
        .iter()
        .enumerate()
        .map(|(k, &f)| {
            let (tq, sp) = (amps[0][k], amps[1][k]);
            let w = 2.0 * PI * f;
            let z = tq / sp - Complex::new(b1, j1 * w);
            ImpedancePoint {
                freq_hz: f,
                re: z.re,
                im: z.im,
                magnitude: z.norm(),
                phase_deg: z.arg().to_degrees(),
                torque_amplitude: tq.norm(),
                speed_amplitude: sp.norm(),
            }
        })
        .collect()
}

/// Errors of `points` against the target `J_L·jω + B_L` (`jl` in kg·m², `bl` in N·m·s/rad)
/// with the default limits of 10 % and 10°, and the bandwidth.
pub fn fidelity(points: &[ImpedancePoint], jl: f64, bl: f64) -> ImpedanceFidelity {
    fidelity_with_limits(points, jl, bl, 10.0, 10.0)
}

/// [`fidelity`] with explicit limits: magnitude error in %, phase error in degrees.
pub fn fidelity_with_limits(
    points: &[ImpedancePoint],
    jl: f64,
    bl: f64,
    max_mag_pct: f64,
    max_phase_deg: f64,
) -> ImpedanceFidelity {
    let mut sorted: Vec<&ImpedancePoint> = points.iter().collect();
    sorted.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
    let mut out = Vec::new();
    let (mut bandwidth, mut first_failure) = (0.0, None);
    for p in &sorted {
        let target = Complex::new(bl, jl * 2.0 * PI * p.freq_hz);
        let z = Complex::new(p.re, p.im);
        let mag_err = 100.0 * (z.norm() - target.norm()) / target.norm();
        let mut dphi = (z.arg() - target.arg()).to_degrees();
        while dphi > 180.0 {
            dphi -= 360.0;
        }
        while dphi <= -180.0 {
            dphi += 360.0;
        }
        let within = mag_err.abs() <= max_mag_pct && dphi.abs() <= max_phase_deg;
        if first_failure.is_none() {
            if within {
                bandwidth = p.freq_hz;
            } else {
                first_failure = Some(p.freq_hz);
            }
        }
        out.push(FidelityPoint {
            freq_hz: p.freq_hz,
            target_magnitude: target.norm(),
            target_phase_deg: target.arg().to_degrees(),
            magnitude_error_pct: mag_err,
            phase_error_deg: dphi,
            within,
        });
    }
    let passing = out.iter().take_while(|q| q.within).count();
    let fit = if passing > 0 {
        &sorted[..passing]
    } else {
        &sorted[..]
    };
    let ws: Vec<f64> = fit.iter().map(|p| 2.0 * PI * p.freq_hz).collect();
    let fitted_jl = fit.iter().zip(&ws).map(|(p, w)| w * p.im).sum::<f64>()
        / ws.iter().map(|w| w * w).sum::<f64>();
    let fitted_bl = fit.iter().map(|p| p.re).sum::<f64>() / fit.len() as f64;
    ImpedanceFidelity {
        jl,
        bl,
        max_magnitude_error_pct: max_mag_pct,
        max_phase_error_deg: max_phase_deg,
        points: out,
        bandwidth_hz: bandwidth,
        first_failure_hz: first_failure,
        fitted_jl,
        fitted_bl,
    }
}

/// Frequencies (Hz) of the excited lines of `y` sampled every `dt` s: peaks of its
/// Hann-windowed spectrum above `rel_threshold` of the largest, each refined to the
/// maximum of the windowed DFT magnitude (golden-section search).
pub fn excited_lines(y: &[f64], dt: f64, rel_threshold: f64) -> Vec<f64> {
    let n = y.len();
    if n < 16 {
        return Vec::new();
    }
    let mean = y.iter().sum::<f64>() / n as f64;
    let hann: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * (i as f64 + 0.5) / n as f64).cos())
        .collect();
    let yw: Vec<f64> = y.iter().zip(&hann).map(|(v, w)| (v - mean) * w).collect();
    let pad = 4;
    let m = (n * pad).next_power_of_two();
    let mut buf: Vec<Complex<f64>> = yw.iter().map(|&v| Complex::new(v, 0.0)).collect();
    buf.resize(m, Complex::new(0.0, 0.0));
    FftPlanner::<f64>::new()
        .plan_fft_forward(m)
        .process(&mut buf);
    let mag: Vec<f64> = buf[..m / 2].iter().map(|c| c.norm()).collect();
    let df = 1.0 / (m as f64 * dt);
    let bin = 1.0 / (n as f64 * dt); // native resolution (Hz)
    let lo = ((2.0 * bin / df).ceil() as usize).max(1); // skip DC and the drift
    let peak = mag[lo.min(mag.len())..].iter().copied().fold(0.0, f64::max);
    if peak <= 0.0 {
        return Vec::new();
    }
    let dtft = |v: &[f64], f: f64| {
        let w = 2.0 * PI * f * dt;
        v.iter()
            .zip(&hann)
            .enumerate()
            .fold(Complex::new(0.0, 0.0), |acc, (i, (&v, &h))| {
                acc + Complex::from_polar(v * h, -w * i as f64)
            })
            .norm()
    };
    let centred: Vec<f64> = y.iter().map(|v| v - mean).collect();
    let mut lines: Vec<f64> = Vec::new();
    for i in lo.max(1)..mag.len() - 1 {
        if mag[i] >= rel_threshold * peak && mag[i] > mag[i - 1] && mag[i] >= mag[i + 1] {
            let f = i as f64 * df;
            if lines.last().is_some_and(|&g| f - g < 2.0 * bin) {
                continue;
            }
            lines.push(golden_max(
                |f| dtft(&centred, f),
                f - df,
                f + df,
                bin * 1e-6,
            ));
        }
    }
    // Leakage-cancelled refinement: fit all lines, then re-tune each one on the signal
    // with the other lines subtracted.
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
                |f| dtft(&clean, f),
                f - 0.5 * bin,
                f + 0.5 * bin,
                bin * 1e-7,
            );
        }
    }
    lines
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

/// `hil impedance`: the emulated impedance seen by the actuator in a multisine run.
#[derive(Debug, Clone, clap::Args)]
pub struct ImpedanceArgs {
    /// Trace of a multisine run with the emulated load.
    pub trace: PathBuf,
    /// Actuator rotor inertia J₁ (kg·m²).
    #[arg(long)]
    pub j1: f64,
    /// Actuator viscous damping B₁ (N·m·s/rad).
    #[arg(long, default_value_t = 0.0)]
    pub b1: f64,
    /// Target load inertia J_L (kg·m²).
    #[arg(long)]
    pub jl: f64,
    /// Target load damping B_L (N·m·s/rad).
    #[arg(long, default_value_t = 0.0)]
    pub bl: f64,
    /// Column of the actuator torque T₁ = Kt·i₁ (N·m).
    #[arg(long, default_value = "td_tq", value_name = "NAME")]
    pub torque: String,
    /// Column of the shaft speed (rad/s).
    #[arg(long, default_value = "Vdmf", value_name = "NAME")]
    pub speed: String,
    /// Excited frequencies (Hz, comma-separated); default: the spectral peaks of the torque.
    #[arg(long, value_delimiter = ',', value_name = "HZ,...")]
    pub freqs: Vec<f64>,
    /// Settling time dropped from the start of the record (s).
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub skip: f64,
    /// Magnitude error limit for the bandwidth (%).
    #[arg(long, default_value_t = 10.0, value_name = "PERCENT")]
    pub max_mag_error: f64,
    /// Phase error limit for the bandwidth (degrees).
    #[arg(long, default_value_t = 10.0, value_name = "DEGREES")]
    pub max_phase_error: f64,
    /// Write a Bode plot (.png or .svg) of the emulated points against the target.
    #[arg(long, value_name = "PNG|SVG")]
    pub plot: Option<PathBuf>,
    /// Write the numbers as JSON.
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
}

/// The result written by `hil impedance --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImpedanceReport {
    /// The trace analysed.
    pub trace: String,
    /// Rows used (after the settling part and rows with NaN were dropped).
    pub rows_used: usize,
    /// Measured points.
    pub points: Vec<ImpedancePoint>,
    /// Errors against the target and the bandwidth.
    pub fidelity: ImpedanceFidelity,
}

fn check_param(name: &str, v: f64, example: &str) -> Result<(), ToolError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ToolError::Input(format!(
            "--{name} {v} is not valid; give a finite non-negative number such as {example}."
        )))
    }
}

/// Measures the impedance of a trace as `args` say (no printing, no files).
pub fn analyse(args: &ImpedanceArgs) -> Result<ImpedanceReport, ToolError> {
    check_param("j1", args.j1, "3.2e-6")?;
    check_param("b1", args.b1, "2.3e-6")?;
    check_param("jl", args.jl, "2e-6")?;
    check_param("bl", args.bl, "1e-5")?;
    check_param("skip", args.skip, "0.5")?;
    check_param("max-mag-error", args.max_mag_error, "10")?;
    check_param("max-phase-error", args.max_phase_error, "10")?;
    if args.jl == 0.0 && args.bl == 0.0 {
        return Err(ToolError::Input(
            "--jl and --bl are both 0, so the target impedance is 0 and relative errors mean nothing; give the load's inertia or damping.".into(),
        ));
    }
    let tr = Trace::read(&args.trace)?;
    let dt = tr.dt()?;
    let (t, tq, sp) = (
        tr.time()?,
        tr.require(&args.torque)?,
        tr.require(&args.speed)?,
    );
    let t_start = t[0] + args.skip;
    let rows: Vec<usize> = (0..tr.len())
        .filter(|&i| t[i] >= t_start - 0.5 * dt && tq[i].is_finite() && sp[i].is_finite())
        .collect();
    let pick = |c: &[f64]| rows.iter().map(|&i| c[i]).collect::<Vec<f64>>();
    let (t, tq, sp) = (pick(t), pick(tq), pick(sp));
    let path = tr.path().display();
    let last_line = tr.line_of_row(tr.len() - 1);
    if rows.len() < 16 {
        return Err(ToolError::Input(format!(
            "{path}:{last_line}:1: only {} usable rows remain after --skip {} s, but the impedance needs at least 16; record longer or skip less.",
            rows.len(),
            args.skip
        )));
    }
    let duration = t[t.len() - 1] - t[0] + dt;
    let freqs = if args.freqs.is_empty() {
        excited_lines(&tq, dt, 0.05)
    } else {
        args.freqs.clone()
    };
    if freqs.is_empty() {
        return Err(ToolError::Input(format!(
            "{path}:1:{}: no excited lines found in `{}`; run a multisine stimulus or pass --freqs.",
            tr.column_number(&args.torque),
            args.torque
        )));
    }
    let nyquist = 0.5 / dt;
    for &f in &freqs {
        if !(f.is_finite() && f > 0.0 && f < nyquist) {
            return Err(ToolError::Input(format!(
                "--freqs: {f} Hz is not valid; give frequencies between 0 and the Nyquist frequency {nyquist} Hz."
            )));
        }
        if f * duration < 1.0 {
            return Err(ToolError::Input(format!(
                "{path}:{last_line}:1: the record after --skip lasts {duration:.4} s, less than one period of {f} Hz; record at least {:.4} s.",
                1.0 / f
            )));
        }
    }
    let mut freqs = freqs;
    freqs.sort_by(f64::total_cmp);
    freqs.dedup();
    let points = impedance(&t, &tq, &sp, &freqs, args.j1, args.b1);
    if points
        .iter()
        .any(|p| !p.re.is_finite() || !p.im.is_finite())
    {
        return Err(ToolError::Input(format!(
            "{path}:1:{}: the speed `{}` has no component at some excited line (or the lines are closer than 1/record length); check the columns and --freqs.",
            tr.column_number(&args.speed),
            args.speed
        )));
    }
    let fid = fidelity_with_limits(
        &points,
        args.jl,
        args.bl,
        args.max_mag_error,
        args.max_phase_error,
    );
    Ok(ImpedanceReport {
        trace: path.to_string(),
        rows_used: rows.len(),
        points,
        fidelity: fid,
    })
}

/// Runs `hil impedance`: prints a table and the bandwidth, writes the optional JSON and plot.
pub fn run(args: &ImpedanceArgs) -> Result<(), ToolError> {
    let report = analyse(args)?;
    print!("{}", table(&report));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report).map_err(|e| {
            ToolError::Runtime(format!("cannot encode the impedance as JSON ({e})."))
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
        plot_bode(path, &report)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// One-line bandwidth summary, e.g. `bandwidth (10 %, 10°): 50 Hz (fails at 100 Hz)`.
pub fn bandwidth_summary(f: &ImpedanceFidelity) -> String {
    let head = format!(
        "bandwidth ({} %, {}°): {} Hz",
        sig(f.max_magnitude_error_pct, 4),
        sig(f.max_phase_error_deg, 4),
        sig(f.bandwidth_hz, 6)
    );
    match f.first_failure_hz {
        Some(x) => format!("{head} (fails at {} Hz)", sig(x, 6)),
        None => format!("{head} (top of the band, no point fails)"),
    }
}

/// The human-readable table printed by `hil impedance`.
pub fn table(r: &ImpedanceReport) -> String {
    let f = &r.fidelity;
    let mut s = format!(
        "{}: {} rows; target J_L = {} kg·m², B_L = {} N·m·s/rad\n\n",
        r.trace,
        r.rows_used,
        sig(f.jl, 4),
        sig(f.bl, 4)
    );
    s += &format!(
        "{:>10} {:>12} {:>9} {:>12} {:>10} {:>11} {:>4}\n",
        "freq (Hz)", "|Z| N·m·s", "∠Z (°)", "|Z_L| N·m·s", "|Z| err %", "∠ err (°)", "ok"
    );
    let mut sorted: Vec<&ImpedancePoint> = r.points.iter().collect();
    sorted.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
    for (p, q) in sorted.iter().zip(&f.points) {
        s += &format!(
            "{:>10.4} {:>12.4e} {:>9.2} {:>12.4e} {:>10.3} {:>11.3} {:>4}\n",
            p.freq_hz,
            p.magnitude,
            p.phase_deg,
            q.target_magnitude,
            q.magnitude_error_pct,
            q.phase_error_deg,
            if q.within { "yes" } else { "NO" }
        );
    }
    s += &format!(
        "\nfitted J_L = {:.5e} kg·m², B_L = {:.5e} N·m·s/rad\n{}\n",
        f.fitted_jl,
        f.fitted_bl,
        bandwidth_summary(f)
    );
    s
}

/// Bode-style plot: |Z| (log-log) and ∠Z (log frequency) of the emulated points against
/// the target line `J_L·jω + B_L`.
pub fn plot_bode(path: &std::path::Path, r: &ImpedanceReport) -> Result<(), ToolError> {
    let f = &r.fidelity;
    let fs: Vec<f64> = r.points.iter().map(|p| p.freq_hz).collect();
    let (lo, hi) = fs
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    let grid: Vec<f64> = (0..=200)
        .map(|i| (lo / 1.5) * ((hi * 1.5) / (lo / 1.5)).powf(i as f64 / 200.0))
        .collect();
    let target: Vec<Complex<f64>> = grid
        .iter()
        .map(|&x| Complex::new(f.bl, f.jl * 2.0 * PI * x))
        .collect();
    let mag: Vec<f64> = r.points.iter().map(|p| p.magnitude).collect();
    let phase: Vec<f64> = r.points.iter().map(|p| p.phase_deg).collect();
    let target_label = format!(
        "target J_L·jω + B_L (J_L = {}, B_L = {})",
        sig(f.jl, 4),
        sig(f.bl, 4)
    );
    let panels = [
        Panel {
            title: "magnitude".into(),
            x_label: "f (Hz)".into(),
            y_label: "|Z| (N·m·s/rad)".into(),
            series: vec![
                Series::line(
                    target_label.clone(),
                    &grid,
                    &target.iter().map(|z| z.norm()).collect::<Vec<_>>(),
                ),
                Series::points("emulated", &fs, &mag),
            ],
            log_x: true,
            log_y: true,
            legend: Legend::UpperLeft,
        },
        Panel {
            title: "phase".into(),
            x_label: "f (Hz)".into(),
            y_label: "∠Z (°)".into(),
            series: vec![
                Series::line(
                    target_label,
                    &grid,
                    &target
                        .iter()
                        .map(|z| z.arg().to_degrees())
                        .collect::<Vec<_>>(),
                ),
                Series::points("emulated", &fs, &phase),
            ],
            log_x: true,
            log_y: false,
            legend: Legend::LowerRight,
        },
    ];
    let title = format!("emulated impedance, {}: {}", r.trace, bandwidth_summary(f));
    plot::draw_panels(path, &title, &panels, 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::tests::assert_png;
    use crate::trace::tests::TempFile;

    const J1: f64 = 3.2e-6;
    const B1: f64 = 2.3e-6;
    const JL: f64 = 2.0e-6;
    const BL: f64 = 1.0e-5;
    const FREQS: [f64; 8] = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0];

    /// Steady-state response of ω to a Schroeder multisine torque through
    /// 1/((J1+JL)s + B1+BL), evaluated per line in closed form.
    fn synthetic(n: usize, dt: f64, speed_delay: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let k = FREQS.len() as f64;
        let mut t = Vec::with_capacity(n);
        let (mut tq, mut sp) = (vec![0.0; n], vec![0.0; n]);
        for i in 0..n {
            t.push(i as f64 * dt);
        }
        for (m, &f) in FREQS.iter().enumerate() {
            let w = 2.0 * PI * f;
            let phi = -PI * (m * (m + 1)) as f64 / k;
            let h = Complex::new(1.0, 0.0) / Complex::new(B1 + BL, (J1 + JL) * w);
            let a = 0.01;
            for i in 0..n {
                tq[i] += a * (w * t[i] + phi).sin();
                sp[i] += a * h.norm() * (w * (t[i] - speed_delay) + phi + h.arg()).sin();
            }
        }
        (t, tq, sp)
    }

    #[test]
    fn pure_inertia_recovers_jl_explicit_freqs() {
        let (t, tq, sp) = synthetic(13_337, 1e-4, 0.0);
        let pts = impedance(&t, &tq, &sp, &FREQS, J1, B1);
        for p in &pts {
            let jl = p.im / (2.0 * PI * p.freq_hz);
            assert!((jl / JL - 1.0).abs() < 0.005, "{} Hz: J_L {jl}", p.freq_hz);
        }
        let fid = fidelity(&pts, JL, BL);
        assert!((fid.fitted_jl / JL - 1.0).abs() < 0.005);
        assert!((fid.fitted_bl / BL - 1.0).abs() < 0.01, "{}", fid.fitted_bl);
        assert_eq!(fid.bandwidth_hz, 200.0);
        assert_eq!(fid.first_failure_hz, None);
        assert!(fid.points.iter().all(|p| p.within));
    }

    #[test]
    fn excited_lines_are_found() {
        let (_, tq, _) = synthetic(5_321, 1e-3, 0.0);
        let found = excited_lines(&tq, 1e-3, 0.05);
        assert_eq!(found.len(), FREQS.len(), "{found:?}");
        for (f, g) in found.iter().zip(FREQS) {
            assert!((f / g - 1.0).abs() < 1e-4, "{f} vs {g}");
        }
    }

    #[test]
    fn delayed_speed_limits_the_bandwidth() {
        // Speed measured 0.5 ms late: phase error 0.18°/Hz, so 10° near 55 Hz.
        let (t, tq, sp) = synthetic(20_000, 1e-4, 5e-4);
        let fid = fidelity(&impedance(&t, &tq, &sp, &FREQS, J1, B1), JL, BL);
        assert_eq!(fid.bandwidth_hz, 20.0, "{fid:?}");
        assert_eq!(fid.first_failure_hz, Some(50.0));
    }

    #[test]
    fn run_detects_lines_and_writes_outputs() {
        let dt = 1e-3;
        let (t, tq, sp) = synthetic(6_000, dt, 0.0);
        let mut csv = String::from("cycle,t,td_tq,Vdmf\n");
        for i in 0..t.len() {
            csv += &format!("{i},{},{},{}\n", t[i], tq[i], sp[i]);
        }
        let f = TempFile::with("imp.csv", &csv);
        let (png, json) = (TempFile::new("imp.png"), TempFile::new("imp.json"));
        let mut args = ImpedanceArgs {
            trace: f.0.clone(),
            j1: J1,
            b1: B1,
            jl: JL,
            bl: BL,
            torque: "td_tq".into(),
            speed: "Vdmf".into(),
            freqs: vec![],
            skip: 0.1,
            max_mag_error: 10.0,
            max_phase_error: 10.0,
            plot: Some(png.0.clone()),
            json: Some(json.0.clone()),
        };
        run(&args).unwrap();
        assert_png(&png.0);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json.0).unwrap()).unwrap();
        let pts = v["points"].as_array().unwrap();
        assert_eq!(pts.len(), 8);
        for p in pts {
            let f = p["freq_hz"].as_f64().unwrap();
            let jl = p["im"].as_f64().unwrap() / (2.0 * PI * f);
            assert!((jl / JL - 1.0).abs() < 0.005, "{f} Hz: J_L {jl}");
        }
        let jl = v["fidelity"]["fitted_jl"].as_f64().unwrap();
        assert!((jl / JL - 1.0).abs() < 0.005, "{jl}");
        let bw = v["fidelity"]["bandwidth_hz"].as_f64().unwrap();
        assert!((bw / 200.0 - 1.0).abs() < 1e-6, "{bw}");

        args.speed = "omega".into();
        assert!(run(&args).unwrap_err().to_string().contains("omega"));
        args.speed = "Vdmf".into();
        args.freqs = vec![9000.0];
        assert_eq!(run(&args).unwrap_err().exit_code(), 2);
        args.freqs = vec![];
        args.skip = 10.0;
        assert!(run(&args).unwrap_err().to_string().contains("--skip"));
    }
}
