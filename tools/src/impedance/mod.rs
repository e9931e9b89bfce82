//! The emulated impedance the actuator sees beyond its own rotor, the measure of fidelity:
//! `Z(jω) = (T₁ − (J₁·jω + B₁)·Ω)/Ω` from a multisine run, with `T₁ = Kt·i₁` the actuator
//! torque and `Ω` the shaft speed, against the target load `J_L·jω + B_L`.
//!
//! Each excited line is measured by a joint least-squares fit of all lines plus an offset
//! and a linear drift over the whole record (after the settling part is dropped): exact for
//! steady-state sinusoids whatever the record length, unlike an FFT bin.

//!
//! - [`fit`]: the line fit, the impedance and its error against the target;
//! - [`report`]: the table, the bandwidth line and the Bode plot.

mod fit;
mod report;

pub use fit::*;
pub use report::*;

use std::path::PathBuf;

use serde::Serialize;

use crate::error::ToolError;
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
