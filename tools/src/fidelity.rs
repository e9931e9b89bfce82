//! The fidelity section of `hil compare` (given `--j1` and `--jl`): besides the speed
//! error, the emulated impedance over frequency against the real run's and the target's
//! (when the runs are multisine runs), and the passivity margin of the emulated load — the
//! energy the emulator put into the rig that a passive load of the target's inertia could
//! not have (`hil_models::fidelity::passivity`) — with a warning for each stretch where it
//! gave back more than a bound.

use std::f64::consts::PI;

use hil_models::fidelity::{self as mf, ActuatorSide, Passivity, RunColumns};
use rustfft::num_complex::Complex;
use serde::Serialize;

use crate::compare::Alignment;
use crate::error::ToolError;
use crate::impedance::{self, ImpedanceArgs, ImpedancePoint};
use crate::plot::sig;
use crate::trace::Trace;

/// Column of the actuator torque Kt₁·i₁ (N·m) the fidelity section reads.
pub const TORQUE: &str = "td_tq";
/// Column of the shaft speed (rad/s) the fidelity section reads.
pub const SPEED: &str = "Vdmf";
/// Magnitude (%) and phase (°) limits of the impedance bandwidths.
pub const IMPEDANCE_LIMITS: (f64, f64) = (10.0, 10.0);

/// The options of `hil compare` for its fidelity section.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct FidelityArgs {
    /// Actuator rotor inertia J₁ (kg·m²); with --jl, adds the fidelity section (impedance
    /// over frequency, passivity of the emulated load).
    #[arg(long)]
    pub j1: Option<f64>,
    /// Actuator viscous damping B₁ (N·m·s/rad).
    #[arg(long, default_value_t = 0.0)]
    pub b1: f64,
    /// Actuator Coulomb friction T_c1 (N·m).
    #[arg(long, default_value_t = 0.0)]
    pub tc1: f64,
    /// Target load inertia J_L (kg·m²).
    #[arg(long)]
    pub jl: Option<f64>,
    /// Target load damping B_L (N·m·s/rad).
    #[arg(long, default_value_t = 0.0)]
    pub bl: f64,
    /// Excited frequencies for the impedance (Hz, comma-separated); default: the
    /// multisine's lines found in `td` (no impedance, with a note, when there are none).
    #[arg(long, value_delimiter = ',', value_name = "HZ,...")]
    pub freqs: Vec<f64>,
    /// Settling time dropped from the start for the impedance (s).
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub skip: f64,
    /// How much the torque samples lag the speed samples (s), taken off before the
    /// impedance is formed: T/2 less the current loop's time constant for a current sampled
    /// at the end of its cycle (0.42e-3 at 1 kHz with the PA228's 2 kHz loop); 0: as read.
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub torque_delay: f64,
    /// Warn where the emulated load gave back more than this share of the actuator's energy
    /// throughput beyond the real run's own worst (%).
    #[arg(long, default_value_t = 1.0, value_name = "PERCENT")]
    pub active_bound: f64,
}

/// The impedance of both runs at one line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImpedanceLine {
    /// Frequency (Hz).
    pub freq_hz: f64,
    /// |Z| of the real run A (N·m·s/rad).
    pub real_magnitude: f64,
    /// ∠Z of A (degrees).
    pub real_phase_deg: f64,
    /// |Z| of the emulated run B (N·m·s/rad).
    pub emulated_magnitude: f64,
    /// ∠Z of B (degrees).
    pub emulated_phase_deg: f64,
    /// |Z_B/Z_A| − 1 (%).
    pub vs_real_magnitude_pct: f64,
    /// ∠(Z_B/Z_A) (degrees).
    pub vs_real_phase_deg: f64,
    /// |Z_B|/|J_L·jω + B_L| − 1 (%).
    pub vs_target_magnitude_pct: f64,
    /// ∠Z_B − ∠(J_L·jω + B_L) (degrees).
    pub vs_target_phase_deg: f64,
}

/// The impedance part of the section.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImpedanceComparison {
    /// Where the lines came from (`--freqs` or the search in `td`).
    pub freqs_from: String,
    /// The torque delay taken off (s).
    pub torque_delay_s: f64,
    /// One entry per line, by frequency.
    pub lines: Vec<ImpedanceLine>,
    /// Highest line up to which every line of B is within the limits of A (Hz; 0: none).
    pub bandwidth_vs_real_hz: f64,
    /// The same against the target J_L·jω + B_L (Hz).
    pub bandwidth_vs_target_hz: f64,
}

/// The energy balance of one run's far side, as reported.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PassivitySummary {
    /// Energy the far side absorbed, J.
    pub absorbed_j: f64,
    /// Energy it dissipated (absorbed less the target inertia's kinetic energy), J.
    pub dissipated_j: f64,
    /// Least energy absorbed at any time, J (below 0: it gave back more than it took).
    pub min_absorbed_j: f64,
    /// The actuator's energy throughput ∫|T₁ω| dt, J.
    pub throughput_j: f64,
    /// Energy the far side put into the rig that a passive load could not have, J.
    pub active_j: f64,
    /// Passivity margin −active/throughput (%; 0 passive, below 0 active).
    pub margin_pct: f64,
}

impl From<&Passivity> for PassivitySummary {
    fn from(p: &Passivity) -> Self {
        PassivitySummary {
            absorbed_j: p.absorbed,
            dissipated_j: p.dissipated,
            min_absorbed_j: p.min_absorbed,
            throughput_j: p.throughput,
            active_j: p.active_energy,
            margin_pct: 100.0 * p.margin,
        }
    }
}

/// The fidelity section of a comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FidelitySection {
    /// Actuator J₁ (kg·m²), B₁ (N·m·s/rad), T_c1 (N·m) as given.
    pub actuator: [f64; 3],
    /// Target J_L (kg·m²), B_L (N·m·s/rad) as given.
    pub target: [f64; 2],
    /// The impedance of both runs, when they are multisine runs (or `--freqs`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub impedance: Option<ImpedanceComparison>,
    /// Why there is no impedance.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub impedance_note: Option<String>,
    /// Energy balance of the real run (what the method reads on a passive load).
    pub real: PassivitySummary,
    /// Energy balance of the emulated run.
    pub emulated: PassivitySummary,
    /// The bound of the warnings (% of the emulated run's throughput).
    pub active_bound_pct: f64,
    /// Rows the energy balance used (both runs finite in t, torque and speed).
    pub rows_used: usize,
    /// One sentence per stretch where the emulated load was active beyond the bound.
    pub warnings: Vec<String>,
}

fn check(name: &str, v: f64, example: &str) -> Result<(), ToolError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ToolError::Input(format!(
            "--{name} {v} is not valid; give a finite non-negative number such as {example}."
        )))
    }
}

/// The fidelity section for traces `a` (real) and `b` (emulated), rows matched by `al`;
/// `None` when neither `--j1` nor `--jl` was given.
pub fn section(
    args: &FidelityArgs,
    a: &Trace,
    b: &Trace,
    al: &Alignment,
) -> Result<Option<FidelitySection>, ToolError> {
    let (j1, jl) = match (args.j1, args.jl) {
        (None, None) => return Ok(None),
        (Some(j1), Some(jl)) => (j1, jl),
        _ => {
            return Err(ToolError::Input(
                "--j1 and --jl go together: the fidelity section needs the actuator's rotor inertia and the target load's (e.g. --j1 3.2e-6 --jl 2e-6).".into(),
            ));
        }
    };
    check("j1", j1, "3.2e-6")?;
    check("b1", args.b1, "2.3e-6")?;
    check("tc1", args.tc1, "4.2e-3")?;
    check("jl", jl, "2e-6")?;
    check("bl", args.bl, "1e-6")?;
    check("active-bound", args.active_bound, "1")?;
    check("torque-delay", args.torque_delay, "0.42e-3")?;
    let (impedance, impedance_note) = impedance_section(args, a, b, j1, jl)?;
    // Rows where both runs have time, torque and speed (a missed cycle leaves a gap,
    // which the energy sums bridge as one longer step).
    let cols = [
        a.require(crate::trace::TIME)?,
        a.require(TORQUE)?,
        a.require(SPEED)?,
        b.require(TORQUE)?,
        b.require(SPEED)?,
    ];
    let rows: Vec<(usize, usize)> = al
        .pairs
        .iter()
        .copied()
        .filter(|&(i, j)| {
            cols.iter()
                .enumerate()
                .all(|(n, c)| c[if n < 3 { i } else { j }].is_finite())
        })
        .collect();
    let pick = |n: usize| -> Vec<f64> {
        rows.iter()
            .map(|&(i, j)| cols[n][if n < 3 { i } else { j }])
            .collect()
    };
    let (t, ta, wa, tb, wb) = (pick(0), pick(1), pick(2), pick(3), pick(4));
    let side = ActuatorSide {
        j: j1,
        b: args.b1,
        coulomb: args.tc1,
    };
    let rep = mf::report(
        &RunColumns {
            t: &t,
            torque: &ta,
            speed: &wa,
        },
        &RunColumns {
            t: &t,
            torque: &tb,
            speed: &wb,
        },
        &side,
        jl,
        args.active_bound / 100.0,
    );
    Ok(Some(FidelitySection {
        actuator: [j1, args.b1, args.tc1],
        target: [jl, args.bl],
        impedance,
        impedance_note,
        real: (&rep.real).into(),
        emulated: (&rep.emulated).into(),
        active_bound_pct: args.active_bound,
        rows_used: t.len(),
        warnings: rep.warnings,
    }))
}

type ImpedanceResult = (Option<ImpedanceComparison>, Option<String>);

fn impedance_section(
    args: &FidelityArgs,
    a: &Trace,
    b: &Trace,
    j1: f64,
    jl: f64,
) -> Result<ImpedanceResult, ToolError> {
    if jl == 0.0 && args.bl == 0.0 {
        return Ok((
            None,
            Some("the target J_L·jω + B_L is 0: no impedance error to give".into()),
        ));
    }
    let of = |tr: &Trace| ImpedanceArgs {
        trace: tr.path().to_path_buf(),
        j1,
        b1: args.b1,
        jl,
        bl: args.bl,
        torque: TORQUE.into(),
        speed: SPEED.into(),
        freqs: args.freqs.clone(),
        skip: args.skip,
        max_mag_error: IMPEDANCE_LIMITS.0,
        max_phase_error: IMPEDANCE_LIMITS.1,
        plot: None,
        json: None,
    };
    let ra = match impedance::analyse(&of(a)) {
        Ok(r) => r,
        // Without --freqs a run that is not a multisine run has no impedance to give.
        Err(ToolError::Input(m)) if args.freqs.is_empty() => {
            return Ok((None, Some(format!("not measured ({m})"))));
        }
        Err(e) => return Err(e),
    };
    // B at A's lines, so that the two are compared line by line.
    let rb = impedance::analyse(&ImpedanceArgs {
        freqs: ra.points.iter().map(|p| p.freq_hz).collect(),
        ..of(b)
    })?;
    let (pa, pb) = (
        deskew(&ra.points, j1, args.b1, args.torque_delay),
        deskew(&rb.points, j1, args.b1, args.torque_delay),
    );
    let lines = line_errors(&pa, &pb, jl, args.bl);
    let band = |f: &dyn Fn(&ImpedanceLine) -> (f64, f64)| {
        lines
            .iter()
            .take_while(|l| {
                let (m, p) = f(l);
                m.abs() <= IMPEDANCE_LIMITS.0 && p.abs() <= IMPEDANCE_LIMITS.1
            })
            .last()
            .map_or(0.0, |l| l.freq_hz)
    };
    Ok((
        Some(ImpedanceComparison {
            freqs_from: ra.freqs_from.clone(),
            torque_delay_s: args.torque_delay,
            bandwidth_vs_real_hz: band(&|l| (l.vs_real_magnitude_pct, l.vs_real_phase_deg)),
            bandwidth_vs_target_hz: band(&|l| (l.vs_target_magnitude_pct, l.vs_target_phase_deg)),
            lines,
        }),
        None,
    ))
}

/// `points` with the torque advanced by `delay` (s): Z + J₁jω + B₁ is T/Ω, which the
/// delay turns by e^{jω·delay} (as `hil_models::fidelity::impedance` does).
fn deskew(points: &[ImpedancePoint], j1: f64, b1: f64, delay: f64) -> Vec<ImpedancePoint> {
    points
        .iter()
        .map(|p| {
            let w = 2.0 * PI * p.freq_hz;
            let own = Complex::new(b1, j1 * w);
            let z = (Complex::new(p.re, p.im) + own) * Complex::from_polar(1.0, w * delay) - own;
            ImpedancePoint {
                re: z.re,
                im: z.im,
                magnitude: z.norm(),
                phase_deg: z.arg().to_degrees(),
                ..p.clone()
            }
        })
        .collect()
}

fn wrap_deg(d: f64) -> f64 {
    let r = d.rem_euclid(360.0);
    if r > 180.0 { r - 360.0 } else { r }
}

/// Line-by-line errors of the emulated points `b` against the real ones `a` (same
/// frequencies, ascending) and against the target `J_L·jω + B_L`.
pub fn line_errors(
    a: &[ImpedancePoint],
    b: &[ImpedancePoint],
    jl: f64,
    bl: f64,
) -> Vec<ImpedanceLine> {
    a.iter()
        .zip(b)
        .map(|(pa, pb)| {
            let za = Complex::new(pa.re, pa.im);
            let zb = Complex::new(pb.re, pb.im);
            let target = Complex::new(bl, jl * 2.0 * PI * pa.freq_hz);
            let rel = zb / za;
            ImpedanceLine {
                freq_hz: pa.freq_hz,
                real_magnitude: za.norm(),
                real_phase_deg: za.arg().to_degrees(),
                emulated_magnitude: zb.norm(),
                emulated_phase_deg: zb.arg().to_degrees(),
                vs_real_magnitude_pct: 100.0 * (rel.norm() - 1.0),
                vs_real_phase_deg: rel.arg().to_degrees(),
                vs_target_magnitude_pct: 100.0 * (zb.norm() / target.norm() - 1.0),
                vs_target_phase_deg: wrap_deg((zb.arg() - target.arg()).to_degrees()),
            }
        })
        .collect()
}

/// The section as printed by `hil compare`.
pub fn table(f: &FidelitySection) -> String {
    let [j1, b1, tc1] = f.actuator;
    let [jl, bl] = f.target;
    let mut s = format!(
        "\nfidelity (actuator J₁ = {} kg·m², B₁ = {} N·m·s/rad, T_c1 = {} N·m; target J_L = {} kg·m², B_L = {} N·m·s/rad)\n",
        sig(j1, 4),
        sig(b1, 4),
        sig(tc1, 4),
        sig(jl, 4),
        sig(bl, 4)
    );
    match (&f.impedance, &f.impedance_note) {
        (Some(z), _) => {
            s += &format!(
                "impedance Z = T₁/Ω − (J₁jω + B₁) of {TORQUE} and {SPEED} (torque advanced by {} s), lines {}:\n",
                sig(z.torque_delay_s, 3),
                z.freqs_from
            );
            s += &format!(
                "{:>9} {:>11} {:>8} {:>11} {:>8} {:>10} {:>9} {:>10} {:>9}\n",
                "f (Hz)",
                "|Z_A|",
                "∠Z_A °",
                "|Z_B|",
                "∠Z_B °",
                "B/A |Z| %",
                "B/A ∠ °",
                "B/tgt |Z| %",
                "B/tgt ∠ °"
            );
            for l in &z.lines {
                s += &format!(
                    "{:>9} {:>11} {:>8.1} {:>11} {:>8.1} {:>+10.1} {:>+9.1} {:>+10.1} {:>+9.1}\n",
                    sig(l.freq_hz, 4),
                    sig(l.real_magnitude, 4),
                    l.real_phase_deg,
                    sig(l.emulated_magnitude, 4),
                    l.emulated_phase_deg,
                    l.vs_real_magnitude_pct,
                    l.vs_real_phase_deg,
                    l.vs_target_magnitude_pct,
                    l.vs_target_phase_deg
                );
            }
            s += &format!(
                "B within {} % and {}° of A up to {} Hz, of the target up to {} Hz\n",
                IMPEDANCE_LIMITS.0,
                IMPEDANCE_LIMITS.1,
                sig(z.bandwidth_vs_real_hz, 4),
                sig(z.bandwidth_vs_target_hz, 4)
            );
        }
        (None, Some(n)) => s += &format!("impedance: {n}\n"),
        (None, None) => {}
    }
    s += &format!(
        "passivity of the far side of the shaft over {} rows (energy, J; active: given back beyond what a passive load of J_L could):\n",
        f.rows_used
    );
    s += &format!(
        "{:<13} {:>11} {:>11} {:>11} {:>11} {:>11} {:>9}\n",
        "run", "absorbed", "dissipated", "least abs.", "throughput", "active", "margin %"
    );
    for (name, p) in [("A (real)", &f.real), ("B (emulated)", &f.emulated)] {
        s += &format!(
            "{:<13} {:>11} {:>11} {:>11} {:>11} {:>11} {:>9.3}\n",
            name,
            sig(p.absorbed_j, 4),
            sig(p.dissipated_j, 4),
            sig(p.min_absorbed_j, 4),
            sig(p.throughput_j, 4),
            sig(p.active_j, 4),
            p.margin_pct
        );
    }
    if f.warnings.is_empty() {
        s += &format!(
            "no active stretch beyond {} % of the throughput (plus the real run's own worst)\n",
            f.active_bound_pct
        );
    }
    for w in &f.warnings {
        s += &format!("warning: {w}\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compare::{CompareArgs, align, compare_traces};
    use crate::trace::tests::TempFile;

    const DT: f64 = 1e-3;
    const J1: f64 = 3.2e-6;
    const B1: f64 = 1e-4;
    const JL: f64 = 2e-6;
    const FREQS: [f64; 3] = [2.0, 5.0, 10.0];

    fn torque(t: f64) -> f64 {
        0.01 + FREQS
            .iter()
            .enumerate()
            .map(|(i, f)| 0.002 * (2.0 * PI * f * t + i as f64).sin())
            .sum::<f64>()
    }

    /// A rigid shaft J₁ + J_L, B₁ + B_L under a torque held over each cycle, integrated
    /// exactly (ZOH); `td_tq` at t_k is the torque of the cycle that has just ended, as a
    /// current sampled at the end of its cycle. Returns the trace and Σω²·T (s·rad²/s²).
    fn shaft_trace(name: &str, bl: f64, n: usize) -> (TempFile, f64) {
        let (j, b) = (J1 + JL, B1 + bl);
        let e = (-b / j * DT).exp();
        let mut s = String::from("cycle,t,td,td_tq,Vdmf\n");
        let (mut w, mut last, mut w2) = (0.0f64, 0.0f64, 0.0);
        for k in 0..n {
            let t = k as f64 * DT;
            let u = torque(t);
            s += &format!("{k},{t},{u},{last},{w}\n");
            let w_next = u / b + (w - u / b) * e;
            w2 += 0.5 * (w * w + w_next * w_next) * DT;
            w = w_next;
            last = u;
        }
        (TempFile::with(name, &s), w2)
    }

    /// The impedance the tool must read from such a trace: with U the held torque,
    /// Ω(z) = G(z)·U(z), G(z) = (1 − e^{−aT})/(B (z − e^{−aT})), a = B/J, and the torque
    /// column z⁻¹U(z), the ratio is 1/(z·G(z)), less the actuator's J₁jω + B₁.
    fn expected(bl: f64, f: f64) -> Complex<f64> {
        let (j, b) = (J1 + JL, B1 + bl);
        let p = (-b / j * DT).exp();
        let z = Complex::from_polar(1.0, 2.0 * PI * f * DT);
        let g = Complex::new((1.0 - p) / b, 0.0) / (z - p);
        Complex::new(1.0, 0.0) / (z * g) - Complex::new(B1, J1 * 2.0 * PI * f)
    }

    fn args(freqs: &[f64]) -> FidelityArgs {
        FidelityArgs {
            j1: Some(J1),
            b1: B1,
            tc1: 0.0,
            jl: Some(JL),
            bl: 5e-5,
            freqs: freqs.to_vec(),
            skip: 1.0,
            torque_delay: 0.0,
            active_bound: 1.0,
        }
    }

    /// A passive far side (B_L = 5e-5) against an active one (B_L = −5e-5, a negative
    /// damping that feeds the shaft): the impedance of each is the closed form of the
    /// sampled rigid shaft to 0.1 % and 0.1°, B relative to A is their ratio to the same
    /// tolerance, the real run's active energy is below 0.01 % of its throughput with no
    /// warning, and the emulated run's is |B_L|·∫ω² dt to 1 % (trapezoid over 1 ms cycles),
    /// with a warning. The lines are found in `td` as well as given.
    #[test]
    fn impedance_and_passivity_of_an_active_far_side() {
        let n = 4000;
        let (fa, _) = shaft_trace("fid_a.csv", 5e-5, n);
        let (fb, w2) = shaft_trace("fid_b.csv", -5e-5, n);
        let (a, b) = (Trace::read(&fa.0).unwrap(), Trace::read(&fb.0).unwrap());
        let al = align(&a, &b).unwrap();
        for freqs in [FREQS.to_vec(), vec![]] {
            let f = section(&args(&freqs), &a, &b, &al).unwrap().unwrap();
            let z = f.impedance.as_ref().expect("multisine lines");
            assert_eq!(z.lines.len(), 3, "{:?}", z.freqs_from);
            for l in &z.lines {
                let (ea, eb) = (expected(5e-5, l.freq_hz), expected(-5e-5, l.freq_hz));
                let close = |m: f64, p: f64, e: Complex<f64>| {
                    (m / e.norm() - 1.0).abs() < 1e-3
                        && wrap_deg(p - e.arg().to_degrees()).abs() < 0.1
                };
                assert!(close(l.real_magnitude, l.real_phase_deg, ea), "{l:?}");
                assert!(
                    close(l.emulated_magnitude, l.emulated_phase_deg, eb),
                    "{l:?}"
                );
                let rel = eb / ea;
                assert!(
                    (l.vs_real_magnitude_pct - 100.0 * (rel.norm() - 1.0)).abs() < 0.1,
                    "{l:?}"
                );
                assert!(
                    (l.vs_real_phase_deg - rel.arg().to_degrees()).abs() < 0.1,
                    "{l:?}"
                );
            }
            assert!(f.real.active_j < 1e-4 * f.real.throughput_j, "{:?}", f.real);
            let want = 5e-5 * w2;
            assert!(
                (f.emulated.active_j / want - 1.0).abs() < 0.01,
                "{} vs {want}",
                f.emulated.active_j
            );
            assert!(f.emulated.margin_pct < -1.0, "{:?}", f.emulated);
            assert_eq!(f.warnings.len(), 1, "{:?}", f.warnings);
            let text = table(&f);
            assert!(
                text.contains("warning: the emulated load was active"),
                "{text}"
            );
        }
    }

    /// `--j1` without `--jl` is bad input (exit 2); neither gives no section; the section
    /// appears in the JSON of `hil compare`.
    #[test]
    fn section_needs_both_inertias_and_reaches_the_json() {
        let (fa, _) = shaft_trace("fid_c.csv", 5e-5, 2000);
        let a = Trace::read(&fa.0).unwrap();
        let al = align(&a, &a).unwrap();
        let only_j1 = FidelityArgs {
            j1: Some(J1),
            ..FidelityArgs::default()
        };
        let e = section(&only_j1, &a, &a, &al).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("--j1 and --jl"), "{e}");
        assert!(
            section(&FidelityArgs::default(), &a, &a, &al)
                .unwrap()
                .is_none()
        );
        assert!(
            compare_traces(&a, &a, &["Vdmf".into()], None)
                .unwrap()
                .fidelity
                .is_none()
        );
        let json = TempFile::new("fid.json");
        crate::compare::run(&CompareArgs {
            reference: fa.0.clone(),
            emulated: fa.0.clone(),
            signals: vec!["Vdmf".into()],
            plot: None,
            json: Some(json.0.clone()),
            max_delay: None,
            fidelity: args(&FREQS),
        })
        .unwrap();
        // A missed cycle (a NaN row) is left out of the energy balance, not spread over it.
        let text = std::fs::read_to_string(&fa.0).unwrap();
        let gap: String = text
            .lines()
            .enumerate()
            .map(|(k, l)| {
                if k == 501 {
                    "500,0.5,NaN,NaN,NaN\n".to_string()
                } else {
                    format!("{l}\n")
                }
            })
            .collect();
        let fg = TempFile::with("fid_gap.csv", &gap);
        let g = Trace::read(&fg.0).unwrap();
        let sec = section(&args(&FREQS), &a, &g, &align(&a, &g).unwrap())
            .unwrap()
            .unwrap();
        assert_eq!(sec.rows_used, 1999);
        assert!(sec.emulated.active_j.is_finite() && sec.emulated.throughput_j > 0.0);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json.0).unwrap()).unwrap();
        let f = &v["fidelity"];
        assert_eq!(f["impedance"]["lines"].as_array().unwrap().len(), 3);
        assert_eq!(f["impedance"]["bandwidth_vs_real_hz"], 10.0);
        assert_eq!(f["warnings"].as_array().unwrap().len(), 0);
    }
}
