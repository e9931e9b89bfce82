//! The tables of docs/emulation.md ("Fidelity on a rig known to a few percent"), printed
//! (ignored: a minute of CPU). `cargo test --release -p hil-models --test doc_figures --
//! --ignored --nocapture --test-threads 1`.

mod common;
use common::*;
use hil_models::emulation::LawSpec;
use hil_models::emulation::harness::Recording;
use hil_models::emulation::search::{Pair, Perturbation};
use hil_models::fidelity::{
    ActuatorSide, RunColumns, impedance, impedance_fidelity, report, speed_error_window,
};
use hil_models::load::LoadSpec;
use hil_models::rig::RigParams;
use hil_models::signal::SignalSpec;
use hil_models::tf::Complex;

fn laws() -> Vec<(&'static str, LawSpec)> {
    vec![
        ("model following (original)", model_following()),
        ("inverse dynamics (paper)", inverse_dynamics()),
        (
            "inverse dynamics + stick–slip",
            inverse_dynamics_stick_slip(),
        ),
        ("adaptive model following", adaptive()),
        (
            "adaptive, Kt measured (kt_spread 0.02)",
            adaptive_measured_kt(),
        ),
    ]
}

fn rms(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
}

fn cols(r: &Recording) -> RunColumns<'_> {
    RunColumns {
        t: &r.t,
        torque: &r.td_tq,
        speed: &r.vdmf,
    }
}

/// Nominal fidelity of every law on both pairs, and at given perturbations.
#[test]
#[ignore = "docs/emulation.md tables"]
fn fidelity_tables() {
    let act = ActuatorSide {
        j: 3.2e-6,
        b: 2.3e-6,
        coulomb: 4.2e-3,
    };
    let perts = [
        ("nominal", Perturbation::none()),
        (
            "all +10 % (Coulomb +20 %)",
            pct([10.0, 10.0, 10.0, 20.0, 10.0, 10.0, 10.0, 20.0, 0.0]),
        ),
        (
            "both Coulomb +20 %",
            pct([0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0, 20.0, 0.0]),
        ),
        (
            "both Kt +10 %",
            pct([0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0]),
        ),
        (
            "load motor's Coulomb +20 %",
            pct([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 20.0, 0.0]),
        ),
        (
            "worst correctable (common ±10/20 %, Kt ±2 %, ±1 % apart)",
            pct([9.0, -11.0, 3.0, -21.0, 11.0, -9.0, 1.0, -19.0, 0.0]),
        ),
        (
            "worst of the box (split)",
            pct([-10.0, -10.0, 10.0, -20.0, 10.0, 10.0, -10.0, 20.0, 0.0]),
        ),
    ];
    for (pn, pair, jl) in [("paper", paper(), 2e-6), ("fan", fan(), 3e-6)] {
        let t = &pair.real.t;
        eprintln!(
            "\n{pn}: law | perturbation | RMS % | max % | chirp RMS % | chirp max % | t1 at rest mA RMS | active energy % of throughput"
        );
        for (ln, law) in laws() {
            for (name, p) in &perts {
                let r = pair.run(&law, p).unwrap();
                let rep = report(&cols(&pair.real), &cols(&r), &act, jl, 0.01);
                let c = speed_error_window(t, &pair.real_speed, &r.vdmf, 0.0, 6.0);
                eprintln!(
                    "| {ln} | {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.1} | {:.2} |",
                    rep.speed.rms_pct,
                    rep.speed.max_pct,
                    c.rms_pct,
                    c.max_pct,
                    1e3 * rms(&r.t1[7500..8000]),
                    -100.0 * rep.emulated.margin
                );
            }
        }
    }
}

/// The emulated-inertia range, nominal and with the rig file's values all +10 % (Coulomb
/// +20 %): the part of the error no sensor can remove (the torque scale).
#[test]
#[ignore = "docs/emulation.md tables"]
fn inertia_range() {
    eprintln!("J_L/J₂ | law | perturbation | range rad/s | RMS % | max %");
    let scale = pct([10.0, 10.0, 10.0, 20.0, 10.0, 10.0, 10.0, 20.0, 0.0]);
    for f in [0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0] {
        let pair = inertia(f);
        for (ln, law) in laws() {
            for (pn, p) in [("nominal", Perturbation::none()), ("all +10 %", scale)] {
                let o = pair.evaluate(&law, &p).unwrap();
                eprintln!(
                    "| {f} | {ln} | {pn} | {:.1} | {:.3} | {:.3} |",
                    o.error.range, o.error.rms_pct, o.error.max_pct
                );
            }
        }
    }
}

/// The impedance tables: the original protocol of graphs/paper_impedance.ron (5 s, the
/// last 4 s analysed, no de-skew) and the corrected one (8 s, the last 4 s, torque
/// de-skewed by T/2 less the current loop's 80 µs), each law against J_L·jω + B_L, and
/// relative to the real rotor measured the same way.
#[test]
#[ignore = "docs/emulation.md tables"]
fn impedance_tables() {
    let dir = params();
    let freqs = [2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 400.0];
    let td: SignalSpec = ron::from_str(&format!(
        "Multisine(freqs_hz: {freqs:?}, amplitude: 0.15, offset: 0.2)"
    ))
    .unwrap();
    let load = LoadSpec::Inertia { j: 2e-6, b: 1e-6 };
    let real = RigParams::load(&dir.join("rig_real_load_noisy.ron")).unwrap();
    let emu = RigParams::load(&dir.join("rig_emulated_load_noisy.ron")).unwrap();
    let target = |f: f64| Complex::new(1e-6, 2e-6 * 2.0 * std::f64::consts::PI * f);
    let row = |name: &str, pts: &[hil_models::fidelity::ImpedancePoint]| {
        let fid = impedance_fidelity(pts, target, 10.0, 10.0);
        let cells: Vec<String> = fid
            .points
            .iter()
            .map(|p| format!("{:+.1} % / {:+.1}°", p.magnitude_pct, p.phase_deg))
            .collect();
        eprintln!(
            "| {name} | {} | {} Hz |",
            cells.join(" | "),
            fid.bandwidth_hz
        );
    };
    let amp_lag = 1.0 / (2.0 * std::f64::consts::PI * 2000.0);
    for (proto, cycles, skip, skew) in [
        ("original (5 s, skip 1 s, no de-skew)", 5000, 1000, 0.0),
        (
            "corrected (8 s, skip 4 s, de-skew 0.42 ms)",
            8000,
            4000,
            0.5e-3 - amp_lag,
        ),
    ] {
        let pair = Pair::new(&dir, &real, &emu, &load, &td, cycles, 1e-3).unwrap();
        let z = |r: &Recording| {
            impedance(
                &r.t[skip..],
                &r.td_tq[skip..],
                &r.vdmf[skip..],
                &freqs,
                3.2e-6,
                2.3e-6,
                skew,
            )
        };
        eprintln!("\n{proto}, against J_L·jω + B_L: f = {freqs:?}");
        let zr = z(&pair.real);
        row("real rotor", &zr);
        let mut rel_rows = Vec::new();
        for (ln, law) in laws() {
            let ze = z(&pair.run(&law, &Perturbation::none()).unwrap());
            row(ln, &ze);
            let rel: Vec<String> = ze
                .iter()
                .zip(&zr)
                .map(|(a, b)| {
                    let q = a.z / b.z;
                    format!(
                        "{:+.1} % / {:+.1}°",
                        100.0 * (q.norm() - 1.0),
                        q.arg().to_degrees()
                    )
                })
                .collect();
            rel_rows.push(format!("| {ln} | {} |", rel.join(" | ")));
        }
        eprintln!("{proto}, relative to the real rotor:");
        for r in rel_rows {
            eprintln!("{r}");
        }
    }
}

/// Every estimator under inverse dynamics and model following (speed loops of 20, 40 and
/// 80 Hz) on the paper's pair, nominal: the tuning behind the graphs' choice of the
/// observer at 40 Hz.
#[test]
#[ignore = "docs/emulation.md tables"]
fn estimator_tuning() {
    use hil_models::estimate::EstimatorSpec;
    let pair = paper();
    for est in [
        EstimatorSpec::FilteredDifference { cutoff_hz: 0.0 },
        EstimatorSpec::FilteredDifference { cutoff_hz: 50.0 },
        EstimatorSpec::LeastSquares { window: 10 },
        EstimatorSpec::TrackingLoop { bandwidth_hz: 30.0 },
        EstimatorSpec::Observer { bandwidth_hz: 40.0 },
        EstimatorSpec::Period { cutoff_hz: 50.0 },
    ] {
        let mut laws = vec![LawSpec::inverse_dynamics(est)];
        for bw in [20.0, 40.0, 80.0] {
            laws.push(LawSpec::ModelFollowing {
                estimator: est,
                bandwidth_hz: bw,
                feedforward: true,
                coulomb_speed: 0.5,
                substeps: 10,
            });
        }
        for law in laws {
            let e = pair.evaluate(&law, &Perturbation::none()).unwrap().error;
            eprintln!("{law:?}: RMS {:.3} %, max {:.3} %", e.rms_pct, e.max_pct);
        }
    }
}
