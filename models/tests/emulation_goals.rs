//! The goals of emulation fidelity on the in-process lockstep harness
//! (`hil_models::emulation::harness`: the simulated rig's cycle order and clamps), with
//! encoder quantisation and current noise on, against the worst perturbations of the load
//! model's rig file that `tests/worst_case_search.rs` found (docs/emulation.md lists them).
//! Vdmf errors are in % of the real-load run's range, as `hil compare` gives them.

mod common;
use common::*;
use hil_models::emulation::harness::Recording;
use hil_models::emulation::search::{Pair, Perturbation};
use hil_models::emulation::{EmulatorRig, LawSpec, stability};
use hil_models::fidelity::{
    ActuatorSide, RunColumns, SpeedError, impedance, impedance_fidelity, report, speed_error,
    speed_error_window,
};
use hil_models::load::LoadSpec;
use hil_models::rig::RigParams;
use hil_models::signal::SignalSpec;
use hil_models::tf::Complex;
use std::io::Write;
use std::sync::OnceLock;

fn paper_pair() -> &'static Pair {
    static P: OnceLock<Pair> = OnceLock::new();
    P.get_or_init(paper)
}

fn fan_pair() -> &'static Pair {
    static P: OnceLock<Pair> = OnceLock::new();
    P.get_or_init(fan)
}

fn err(pair: &Pair, law: &LawSpec, p: &Perturbation) -> SpeedError {
    pair.evaluate(law, p).unwrap().error
}

fn show(what: &str, e: &SpeedError) {
    eprintln!("{what}: RMS {:.3} %, max {:.3} %", e.rms_pct, e.max_pct);
}

/// The harness runs a pair cycle for cycle as `hil run` does: model following and inverse
/// dynamics on the paper's pair reproduce the end-to-end figures of tests/emulation.rs
/// (0.147 % / 0.500 % and 0.670 % / 3.893 %, docs/emulation.md) to 0.001 %.
#[test]
fn harness_reproduces_the_end_to_end_figures() {
    let pair = paper_pair();
    let mf = err(pair, &model_following(), &Perturbation::none());
    let id = err(pair, &inverse_dynamics(), &Perturbation::none());
    show("model following, nominal", &mf);
    show("inverse dynamics, nominal", &id);
    for (e, rms, max) in [(mf, 0.147, 0.500), (id, 0.670, 3.893)] {
        assert!((e.rms_pct - rms).abs() < 1e-3, "{e:?}");
        assert!((e.max_pct - max).abs() < 1e-3, "{e:?}");
    }
}

/// Goal 4, the passivity part of the fidelity report: nominal, the adaptive law gives back
/// less than 0.2 % of the actuator's energy throughput and no warning; at the worst corner
/// of the issue's box (the load motor's friction over-compensated by a third) the emulated
/// rotor drives the rig — it delivers more energy than it ever took (strictly active) — and
/// the report warns.
#[test]
fn fidelity_report_warns_where_the_emulation_is_active() {
    let pair = paper_pair();
    let act = ActuatorSide {
        j: 3.2e-6,
        b: 2.3e-6,
        coulomb: 4.2e-3,
    };
    let cols = |r: &Recording| -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        (r.t.clone(), r.td_tq.clone(), r.vdmf.clone())
    };
    let (rt, rq, rw) = cols(&pair.real);
    let real = RunColumns {
        t: &rt,
        torque: &rq,
        speed: &rw,
    };
    for (p, active) in [(Perturbation::none(), false), (pct(WORST_FULL_PAPER), true)] {
        let r = pair.run(&adaptive(), &p).unwrap();
        let (t, q, w) = cols(&r);
        let emu = RunColumns {
            t: &t,
            torque: &q,
            speed: &w,
        };
        let rep = report(&real, &emu, &act, 2e-6, 0.01);
        eprintln!(
            "{p}: active {:.3e} J of {:.3} J throughput, least absorbed {:.3e} J; {:?}",
            rep.emulated.active_energy,
            rep.emulated.throughput,
            rep.emulated.min_absorbed,
            rep.warnings
        );
        assert!((rep.speed.rms_pct - err(pair, &adaptive(), &p).rms_pct).abs() < 1e-12);
        if active {
            assert!(!rep.warnings.is_empty());
            assert!(rep.emulated.min_absorbed < -0.05 * rep.emulated.throughput);
        } else {
            assert!(rep.warnings.is_empty(), "{:?}", rep.warnings);
            assert!(rep.emulated.active_energy < 2e-3 * rep.emulated.throughput);
        }
    }
}

/// Goal 1 where the rig allows it. Errors common to both motors' parameters (±10 % on J
/// and B, ±20 % on Coulomb friction) are identified online; Kt measured from the back-EMF
/// (±2 %, `kt_spread: 0.02`); the two motors within ±1 % of each other (what no sensor
/// sees). At the worst corners the search found (`common_mode_box`, KT=2 DIFF=1) adaptive
/// model following keeps the paper's and the fan's pairs within 1 % RMS and 3 % max, where
/// the original model following is at least twice as far off.
#[test]
fn adaptive_meets_the_bound_for_errors_common_to_both_motors() {
    for (name, pair, p) in [
        ("paper", paper_pair(), WORST_COMMON_PAPER),
        ("fan", fan_pair(), WORST_COMMON_FAN),
    ] {
        let p = pct(p);
        let a = err(pair, &adaptive_measured_kt(), &p);
        let mf = err(pair, &model_following(), &p);
        show(&format!("{name}, adaptive, {p}"), &a);
        show(&format!("{name}, model following, {p}"), &mf);
        assert!(a.rms_pct <= 1.0 && a.max_pct <= 3.0, "{name}: {a:?}");
        assert!(mf.rms_pct > 2.0 * a.rms_pct, "{name}: {mf:?} vs {a:?}");
    }
}

/// The issue's box (every parameter ±10 %, Coulomb ±20 %, in any combination) is beyond any
/// law (tests/emulation_limits.rs). At the worst corner the search found for the adaptive
/// law — the two motors' errors opposite, a split no sensor of the rig sees — the paper's
/// inverse dynamics, which uses none of the actuator's parameters, loses as much (within
/// 5 %): the error is the split's, not the law's.
#[test]
fn issue_box_worst_case_is_the_unobservable_split() {
    let pair = paper_pair();
    let p = pct(WORST_FULL_PAPER);
    let a = err(pair, &adaptive(), &p);
    let id = err(pair, &inverse_dynamics(), &p);
    show(&format!("adaptive, {p}"), &a);
    show("inverse dynamics, same", &id);
    assert!(a.rms_pct > 2.0 && a.max_pct > 6.0, "{a:?}");
    assert!(
        (a.rms_pct / id.rms_pct - 1.0).abs() < 0.05,
        "{a:?} vs {id:?}"
    );
}

/// Goal 2, range: emulated inertia at 0.2× and 20× the load motor's own, each against a
/// real inertia of that size, within 1 % RMS and 3 % max; `stability` (the `hil check`
/// guard) passes both, also with the true inertia and Kt ±10 % off.
#[test]
fn inertia_range_ends() {
    let r = RigParams::load(&params().join("rig_emulated_load_noisy.ron")).unwrap();
    let er = EmulatorRig::from_rig(&r, 1e-3).unwrap();
    for f in [0.2, 20.0] {
        let pair = inertia(f);
        let e = err(&pair, &adaptive(), &Perturbation::none());
        show(&format!("adaptive, {f}× J₂"), &e);
        assert!(e.rms_pct <= 1.0 && e.max_pct <= 3.0, "{f}×: {e:?}");
        let s = stability(&adaptive(), &pair.load, &er).unwrap();
        assert!(s.stable, "{f}×: {s:?}");
    }
}

/// Goal 2, impedance: under the multisine of graphs/paper_impedance_adaptive.ron (8 s, the
/// last 4 s analysed so that the drift of the mean speed has settled; torque samples
/// de-skewed by T/2 less the 80 µs lag of the 2 kHz current loop, `fidelity::impedance`)
/// the emulated Parker rotor's impedance is within 10 % and 10° of J_L·jω + B_L at 2–50 Hz,
/// and within 10 % and 10° of the real rotor's measured the same way. The real rotor
/// itself, so measured, is within 3 % and 7° of the target there (2.7 %, −6.7° at 2 Hz).
#[test]
fn impedance_within_10_percent_and_10_degrees_to_50_hz() {
    let dir = params();
    let freqs = [2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 400.0];
    let td: SignalSpec = ron::from_str(&format!(
        "Multisine(freqs_hz: {freqs:?}, amplitude: 0.15, offset: 0.2)"
    ))
    .unwrap();
    let load = LoadSpec::Inertia { j: 2e-6, b: 1e-6 };
    let real = RigParams::load(&dir.join("rig_real_load_noisy.ron")).unwrap();
    let emu = RigParams::load(&dir.join("rig_emulated_load_noisy.ron")).unwrap();
    let pair = Pair::new(&dir, &real, &emu, &load, &td, 8000, 1e-3).unwrap();
    let skew = 0.5e-3 - 1.0 / (2.0 * std::f64::consts::PI * 2000.0);
    let z = |r: &Recording| {
        let s = 4000;
        impedance(
            &r.t[s..],
            &r.td_tq[s..],
            &r.vdmf[s..],
            &freqs,
            3.2e-6,
            2.3e-6,
            skew,
        )
    };
    let target = |f: f64| Complex::new(1e-6, 2e-6 * 2.0 * std::f64::consts::PI * f);
    let zr = z(&pair.real);
    let za = z(&pair.run(&adaptive(), &Perturbation::none()).unwrap());
    let real_fid = impedance_fidelity(&zr, target, 3.0, 7.0);
    let fid = impedance_fidelity(&za, target, 10.0, 10.0);
    for ((a, r), (q, b)) in fid
        .points
        .iter()
        .zip(&real_fid.points)
        .zip(za.iter().zip(&zr))
    {
        let rel = q.z / b.z;
        eprintln!(
            "{:5} Hz: adaptive {:+6.1} % {:+6.1}° (relative to the real {:+6.1} % {:+6.1}°); real {:+6.1} % {:+6.1}°",
            a.freq_hz,
            a.magnitude_pct,
            a.phase_deg,
            100.0 * (rel.norm() - 1.0),
            rel.arg().to_degrees(),
            r.magnitude_pct,
            r.phase_deg
        );
        if a.freq_hz <= 50.0 {
            assert!(
                r.within,
                "the measurement itself at {} Hz: {r:?}",
                a.freq_hz
            );
            assert!(
                (rel.norm() - 1.0).abs() <= 0.1 && rel.arg().to_degrees().abs() <= 10.0,
                "{} Hz relative: {rel}",
                a.freq_hz
            );
        }
    }
    assert!(fid.bandwidth_hz >= 50.0, "{fid:?}");
}

/// Goal 3, friction at reversals: inverse dynamics with the stick–slip friction observer
/// keeps the chirp window (0–6 s, 122 reversals) within 0.3 % RMS of its range where the
/// paper's tanh(ω̂/0.5) compensation loses 3.9 %; at standstill (7.5–8 s) the load current
/// varies by less than 5 mA RMS for both new laws, where the original laws' vary by
/// 10–30 mA. Writes out/breakaway_<law>.csv and out/reversal_<law>.csv (traces of the
/// paper's six columns) around where the paper's law errs most, for docs/emulation.md.
#[test]
fn friction_at_reversals_and_standstill() {
    let pair = paper_pair();
    let t: Vec<f64> = (0..pair.cycles).map(|k| k as f64 * pair.dt).collect();
    let laws = [
        ("id", inverse_dynamics()),
        ("idss", inverse_dynamics_stick_slip()),
        ("mf", model_following()),
        ("amf", adaptive()),
    ];
    let runs: Vec<_> = laws
        .iter()
        .map(|(_, l)| pair.run(l, &Perturbation::none()).unwrap())
        .collect();
    let rms = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let mut chirp = Vec::new();
    let mut still = Vec::new();
    for ((name, _), r) in laws.iter().zip(&runs) {
        let c = speed_error_window(&t, &pair.real_speed, &r.vdmf, 0.0, 6.0);
        let s = rms(&r.t1[7500..8000]);
        eprintln!(
            "{name}: chirp window RMS {:.3} % max {:.3} %; t1 at standstill {:.1} mA RMS",
            c.rms_pct,
            c.max_pct,
            1e3 * s
        );
        chirp.push(c);
        still.push(s);
    }
    assert!(chirp[0].rms_pct > 2.0, "the paper's law: {:?}", chirp[0]);
    assert!(chirp[1].rms_pct < 0.3, "stick–slip: {:?}", chirp[1]);
    assert!(still[0] > 0.008 && still[2] > 0.008, "{still:?}");
    assert!(still[1] < 0.005 && still[3] < 0.005, "{still:?}");
    let whole = speed_error(&pair.real_speed, &runs[1].vdmf);
    assert!(whole.rms_pct < 0.1, "{whole:?}");
    // Plot-ready traces (the paper's six columns, `hil compare` reads them) of 60 ms: the
    // first breakaway (where the paper's law errs most in 0–0.5 s) and the speed reversal
    // of the chirp across which its error grows most.
    let e = |k: usize| runs[0].vdmf[k] - pair.real_speed[k];
    let breakaway = (0..500)
        .max_by(|&a, &b| e(a).abs().total_cmp(&e(b).abs()))
        .unwrap();
    let reversal = (520..5960)
        .filter(|&k| pair.real_speed[k - 1].signum() != pair.real_speed[k].signum())
        .max_by(|&a, &b| {
            let growth = |k: usize| (e(k + 20) - e(k - 20)).abs();
            growth(a).total_cmp(&growth(b))
        })
        .unwrap();
    let windows = [("breakaway", breakaway), ("reversal", reversal)];
    let dir = params().join("../out");
    std::fs::create_dir_all(&dir).unwrap();
    let real_run = {
        let mut sig = pair.td.build(&pair.base_dir).unwrap();
        let real = RigParams::load(&params().join("rig_real_load_noisy.ron")).unwrap();
        hil_models::emulation::harness::run_lockstep(
            &real,
            &pair.base_dir,
            &mut sig,
            None,
            pair.cycles,
            pair.dt,
        )
        .unwrap()
    };
    for (what, k0) in windows {
        let window = k0.saturating_sub(20)..(k0 + 40).min(pair.cycles);
        let named =
            std::iter::once(("real", &real_run)).chain(laws.iter().map(|(n, _)| *n).zip(&runs));
        for (name, r) in named {
            let path = dir.join(format!("{what}_{name}.csv"));
            let mut f = std::fs::File::create(path).unwrap();
            writeln!(f, "cycle,t,td,td_tq,pdm,Vdmf,t1,t1_tq").unwrap();
            for k in window.clone() {
                writeln!(
                    f,
                    "{k},{},{},{},{},{},{},{}",
                    r.t[k], r.td[k], r.td_tq[k], r.pdm[k], r.vdmf[k], r.t1[k], r.t1_tq[k]
                )
                .unwrap();
            }
        }
    }
}

/// Worst corner of the issue's box for adaptive model following on the paper's pair (the
/// search's result, % in `Perturbation::NAMES` order).
const WORST_FULL_PAPER: [f64; 9] = [-10.0, -10.0, 10.0, -20.0, 10.0, 10.0, -10.0, 20.0, 0.0];
/// Worst corners with errors common to both motors (Kt ±2 %) and ±1 % between them.
const WORST_COMMON_PAPER: [f64; 9] = [9.0, -11.0, 3.0, -21.0, 11.0, -9.0, 1.0, -19.0, 0.0];
const WORST_COMMON_FAN: [f64; 9] = [11.0, -9.0, -3.0, 21.0, 9.0, -11.0, -1.0, 19.0, 0.0];

/// The rig files given to the end-to-end graphs are the corners these tests use: each
/// parameter of params/rig_emulated_load_noisy_{worst,common,common_fan}.ron is the nominal
/// one off by the corner's error (to the 6 digits the files carry).
#[test]
fn perturbed_rig_files_are_the_searched_corners() {
    let load = |n: &str| {
        let p = RigParams::load(&params().join(n)).unwrap();
        EmulatorRig::from_rig(&p, 1e-3).unwrap()
    };
    let nominal = load("rig_emulated_load_noisy.ron");
    for (file, corner) in [
        ("rig_emulated_load_noisy_worst.ron", WORST_FULL_PAPER),
        ("rig_emulated_load_noisy_common.ron", WORST_COMMON_PAPER),
        ("rig_emulated_load_noisy_common_fan.ron", WORST_COMMON_FAN),
    ] {
        let got = load(file);
        let want = pct(corner).apply(&nominal);
        for (a, b) in [(&got.actuator, &want.actuator), (&got.motor, &want.motor)] {
            for (x, y) in [(a.j, b.j), (a.b, b.b), (a.kt, b.kt), (a.coulomb, b.coulomb)] {
                assert!((x / y - 1.0).abs() < 1e-5, "{file}: {x} vs {y}");
            }
        }
    }
}
