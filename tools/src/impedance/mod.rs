//! The emulated impedance the actuator sees beyond its own rotor, the measure of fidelity:
//! `Z(jω) = (T₁ − (J₁·jω + B₁)·Ω)/Ω` from a multisine run, with `T₁ = Kt·i₁` the actuator
//! torque and `Ω` the shaft speed, against the target load `J_L·jω + B_L`.
//!
//! Each excited line is measured by a joint least-squares fit of all lines plus an offset
//! and a linear drift over the whole record (after the settling part is dropped): exact for
//! steady-state sinusoids whatever the record length, unlike an FFT bin.

//!
//! - `fit`: the line fit, the impedance and its error against the target;
//! - [`lines`]: finding the excited lines when `--freqs` is not given (or refusing);
//! - `report`: the table, the bandwidth line and the Bode plot.

mod fit;
pub mod lines;
mod report;

pub use fit::*;
pub use report::*;

use std::path::PathBuf;

use serde::Serialize;

use crate::error::ToolError;
use crate::plot::sig;
use crate::trace::Trace;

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
    /// Excited frequencies (Hz, comma-separated); default: the steady lines of a multisine
    /// found in the stimulus column `td` (or in the torque column when the trace has no
    /// `td`); refused, exit 2, when there are none.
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
    /// Column of the actuator torque (N·m).
    pub torque: String,
    /// Column of the shaft speed (rad/s).
    pub speed: String,
    /// Where the frequencies came from: `--freqs`, or the search that found them.
    pub freqs_from: String,
    /// Measured points.
    pub points: Vec<ImpedancePoint>,
    /// Errors against the target and the bandwidth.
    pub fidelity: ImpedanceFidelity,
}

/// The column searched for the excited lines when `--freqs` is not given (the paper's
/// stimulus td); the torque column when a trace has no such column.
pub const STIMULUS: &str = "td";

fn check_param(name: &str, v: f64, example: &str) -> Result<(), ToolError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ToolError::Input(format!(
            "--{name} {v} is not valid; give a finite non-negative number such as {example}."
        )))
    }
}

/// An input error unless column `name` of `tr` is in `unit` (when the trace says its unit).
fn check_unit(tr: &Trace, name: &str, unit: &str, flag: &str, hint: &str) -> Result<(), ToolError> {
    match tr.unit(name) {
        Some(u) if u != unit => Err(ToolError::Input(format!(
            "{}:{}:{}: `{name}` is in {}, but --{flag} needs a column in {unit}; {hint}.",
            tr.path().display(),
            tr.header_line(),
            tr.column_number(name),
            if u.is_empty() {
                "no unit (a count or flag)".to_string()
            } else {
                u.to_string()
            },
        ))),
        _ => Ok(()),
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
    check_unit(
        &tr,
        &args.torque,
        "N·m",
        "torque",
        "give the actuator torque Kt·i₁, e.g. --torque td_tq",
    )?;
    check_unit(
        &tr,
        &args.speed,
        "rad/s",
        "speed",
        "give the shaft speed, e.g. --speed Vdmf",
    )?;
    // Without --freqs the lines are searched in the stimulus, the cleanest view of the
    // excitation (no noise, no distortion); in the torque when there is no stimulus column.
    let source = if tr.col(STIMULUS).is_some() {
        STIMULUS
    } else {
        args.torque.as_str()
    };
    let searched = tr.require(source)?;
    let t_start = t[0] + args.skip;
    let rows: Vec<usize> = (0..tr.len())
        .filter(|&i| {
            t[i] >= t_start - 0.5 * dt
                && tq[i].is_finite()
                && sp[i].is_finite()
                && (!args.freqs.is_empty() || searched[i].is_finite())
        })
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
    let (freqs, freqs_from) = if args.freqs.is_empty() {
        let col = tr.column_number(source);
        let search = lines::find_lines(&pick(searched), dt).ok_or_else(|| {
            ToolError::Input(format!(
                "{path}:{last_line}:1: {} usable rows are too few to look for the excited lines ({} windows of {} samples); give them with --freqs (e.g. --freqs 2,5,10).",
                rows.len(),
                lines::WINDOWS,
                lines::MIN_WINDOW
            ))
        })?;
        if search.lines.is_empty() {
            let closest = match search.best_miss {
                Some((f, r)) => format!(
                    " (the strongest candidate, at {} Hz, is {} dB over the floor in its weakest window)",
                    sig(f, 4),
                    (10.0 * r.log10()).round() + 0.0
                ),
                None => String::new(),
            };
            return Err(ToolError::Input(format!(
                "{path}:{}:{col}: found no multisine excitation in `{}`: no line stands {:.0} dB above the spectrum's floor in all {} windows{closest}; record a multisine run, or give the excited frequencies with --freqs (e.g. --freqs 2,5,10).",
                tr.header_line(),
                source,
                10.0 * lines::MIN_LINE_TO_FLOOR.log10(),
                search.windows
            )));
        }
        let from = format!(
            "found in `{}`: {} lines at least {:.0} dB above the floor in all {} windows ({} Hz resolution, searched from {} Hz up){}",
            source,
            search.lines.len(),
            10.0 * lines::MIN_LINE_TO_FLOOR.log10(),
            search.windows,
            sig(search.resolution_hz, 3),
            sig(search.lowest_hz, 3),
            if search.weak.is_empty() {
                String::new()
            } else {
                format!(
                    "; {} weaker steady lines (over {:.0} dB below the strongest) left out as distortion",
                    search.weak.len(),
                    10.0 * lines::MAX_BELOW_STRONGEST.log10()
                )
            }
        );
        (search.freqs(), from)
    } else {
        (args.freqs.clone(), "--freqs".to_string())
    };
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
            "{path}:{}:{}: the speed `{}` has no component at some excited line (or the lines are closer than 1/record length); check the columns and --freqs.",
            tr.header_line(),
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
        torque: args.torque.clone(),
        speed: args.speed.clone(),
        freqs_from,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::tests::assert_png;
    use crate::trace::tests::TempFile;
    use rustfft::num_complex::Complex;
    use std::f64::consts::PI;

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

    /// Gaussian noise of standard deviation `sigma`, deterministic (xorshift + Box–Muller).
    fn noise(n: usize, sigma: f64, seed: u64) -> Vec<f64> {
        let mut x = seed.max(1);
        let mut uniform = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| {
                let (u, v) = (uniform().max(1e-300), uniform());
                sigma * (-2.0 * u.ln()).sqrt() * (2.0 * PI * v).cos()
            })
            .collect()
    }

    /// A 0.5–20 Hz linear chirp over `n` samples, then a step (the paper's real-load td).
    fn chirp(n: usize, dt: f64) -> Vec<f64> {
        let dur = 0.75 * n as f64 * dt;
        (0..n)
            .map(|i| {
                let t = i as f64 * dt;
                if t < dur {
                    let phase = 2.0 * PI * (0.5 * t + 0.5 * (20.0 - 0.5) / dur * t * t);
                    0.2 * phase.sin()
                } else {
                    0.25
                }
            })
            .collect()
    }

    #[test]
    fn finds_exactly_the_excited_lines_in_noise_and_none_elsewhere() {
        let dt = 1e-3;
        // Good: the multisine (0.01 per line) in noise of 2e-4 rms, plus two distortion
        // products 26 dB down (35 Hz = 2·20 − 5 and 150 Hz = 100 + 50, 5e-4 each), steady
        // lines that are no excitation.
        let (t, tq, _) = synthetic(5_321, dt, 0.0);
        let hum = noise(tq.len(), 2e-4, 7);
        let y: Vec<f64> = (0..tq.len())
            .map(|i| {
                let tt = t[i];
                tq[i]
                    + hum[i]
                    + 5e-4 * ((2.0 * PI * 35.0 * tt).sin() + (2.0 * PI * 150.0 * tt).cos())
            })
            .collect();
        let s = lines::find_lines(&y, dt).unwrap();
        let found = s.freqs();
        assert_eq!(found.len(), FREQS.len(), "{found:?}");
        // Each within 1/(360·T) Hz: the phase of a line drifts by less than 1° over the record.
        let tol = 1.0 / (360.0 * tq.len() as f64 * dt);
        for (f, g) in found.iter().zip(FREQS) {
            assert!((f - g).abs() < tol, "{f} vs {g} (±{tol})");
        }
        let weak: Vec<f64> = s.weak.iter().map(|l| l.freq_hz.round()).collect();
        assert_eq!(weak, [35.0, 150.0], "{:?}", s.weak);
        // Bad: noise alone, and a chirp with a step, have no steady line.
        let s = lines::find_lines(&noise(5_321, 0.005, 11), dt).unwrap();
        assert!(s.lines.is_empty(), "noise: {:?}", s.lines);
        let (best_f, best_r) = s.best_miss.unwrap();
        assert!(best_r < lines::MIN_LINE_TO_FLOOR, "{best_f} Hz: {best_r}");
        let s = lines::find_lines(&chirp(8_000, dt), dt).unwrap();
        assert!(s.lines.is_empty(), "chirp: {:?}", s.lines);
        // Too short for 4 windows of 64 samples.
        assert!(lines::find_lines(&tq[..150], dt).is_none());
    }

    #[test]
    fn delayed_speed_limits_the_bandwidth() {
        // Speed measured 0.5 ms late: phase error 0.18°/Hz, so 10° near 55 Hz.
        let (t, tq, sp) = synthetic(20_000, 1e-4, 5e-4);
        let fid = fidelity(&impedance(&t, &tq, &sp, &FREQS, J1, B1), JL, BL);
        assert_eq!(fid.bandwidth_hz, 20.0, "{fid:?}");
        assert_eq!(fid.first_failure_hz, Some(50.0));
    }

    /// A trace file with `td` (the stimulus), `td_tq` and `Vdmf`.
    fn stimulus_trace(name: &str, td: &[f64], dt: f64) -> TempFile {
        let hum = noise(td.len(), 0.01, 3);
        let mut csv = String::from("cycle,t,td,td_tq,Vdmf\n");
        let mut w = 0.0;
        for (i, &u) in td.iter().enumerate() {
            let tq = 0.0373 * (u + hum[i]);
            w += dt * (tq - (B1 + BL) * w) / (J1 + JL);
            csv += &format!("{i},{},{u},{tq},{w}\n", i as f64 * dt);
        }
        TempFile::with(name, &csv)
    }

    fn args_for(trace: &TempFile) -> ImpedanceArgs {
        ImpedanceArgs {
            trace: trace.0.clone(),
            j1: J1,
            b1: B1,
            jl: JL,
            bl: BL,
            torque: "td_tq".into(),
            speed: "Vdmf".into(),
            freqs: vec![],
            skip: 0.0,
            max_mag_error: 10.0,
            max_phase_error: 10.0,
            plot: None,
            json: None,
        }
    }

    #[test]
    fn without_freqs_a_chirp_is_refused_and_a_multisine_is_measured() {
        let dt = 1e-3;
        // Bad: a chirp and a step, as in the paper's real-load run.
        let f = stimulus_trace("imp-chirp.csv", &chirp(8_000, dt), dt);
        let e = analyse(&args_for(&f)).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        let m = e.to_string();
        assert!(m.contains("no multisine excitation in `td`"), "{m}");
        assert!(m.contains("--freqs"), "{m}");
        // Good: a multisine in td; the noisy torque is not where the lines are searched.
        let (_, ms, _) = synthetic(6_000, dt, 0.0);
        let td: Vec<f64> = ms.iter().map(|v| 20.0 * v + 0.2).collect();
        let f = stimulus_trace("imp-ms.csv", &td, dt);
        let r = analyse(&args_for(&f)).unwrap();
        assert!(
            r.freqs_from.starts_with("found in `td`: 8 lines"),
            "{}",
            r.freqs_from
        );
        let got: Vec<f64> = r.points.iter().map(|p| p.freq_hz).collect();
        assert_eq!(got.len(), FREQS.len());
        for (f, g) in got.iter().zip(FREQS) {
            assert!((f / g - 1.0).abs() < 1e-6, "{f} vs {g}");
        }
    }

    #[test]
    fn units_from_the_sidecar_must_fit_the_columns() {
        use crate::trace::tests::{meta_json, with_sidecar};
        let (t, tq, sp) = synthetic(3_000, 1e-3, 0.0);
        let mut csv = String::from("cycle,t,td_tq,Vdmf\n");
        for i in 0..t.len() {
            csv += &format!("{i},{},{},{}\n", t[i], tq[i], sp[i]);
        }
        let cols = |tq_unit| {
            meta_json(&[
                ("cycle", "", ""),
                ("t", "s", ""),
                ("td_tq", tq_unit, ""),
                ("Vdmf", "rad/s", ""),
            ])
        };
        // Bad: the sidecar says the torque column is a voltage.
        let (f, side) = with_sidecar("imp-units.csv", &csv, &cols("V"));
        let args = ImpedanceArgs {
            freqs: FREQS.to_vec(),
            ..args_for(&f)
        };
        let m = analyse(&args).unwrap_err().to_string();
        assert!(
            m.contains(":1:3:") && m.contains("`td_tq` is in V") && m.contains("N·m"),
            "{m}"
        );
        // Good: N·m.
        std::fs::write(&side.0, cols("N·m")).unwrap();
        assert_eq!(analyse(&args).unwrap().points.len(), FREQS.len());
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
            skip: 0.1,
            plot: Some(png.0.clone()),
            json: Some(json.0.clone()),
            ..args_for(&f)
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

        assert!(v["freqs_from"].as_str().unwrap().contains("8 lines"), "{v}");
        // The same bandwidth as with the right --freqs.
        let found = analyse(&args).unwrap();
        args.freqs = FREQS.to_vec();
        let given = analyse(&args).unwrap();
        assert_eq!(given.freqs_from, "--freqs");
        assert!((found.fidelity.bandwidth_hz / given.fidelity.bandwidth_hz - 1.0).abs() < 1e-5);
        args.freqs = vec![];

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
