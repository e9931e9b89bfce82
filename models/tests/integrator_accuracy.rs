//! The exponential integrator (the default method) against RK4 (the reference) on every rig
//! file in `params/`: every sensor signal within 1e-6 of that signal's range over the run.
//!
//! Reference: RK4 with a fixed, fine number of substeps N per 1 ms cycle, checked against
//! RK4 with 2N (the two must agree to a quarter of the tolerance, so that a failure is the
//! tested method's and not the reference's); the tested method is compared with the 2N run.
//! RK4 is fourth order where the right-hand side is smooth but only low order at the kinks
//! of the amplifier limits, hence a finer N for the saturating runs.
//!
//! Encoder counts must be equal at every sample, except where the reference angle lies
//! within the angle tolerance tol_θ (1e-6 of the angle's range) of a count boundary. Edge
//! times must agree within 1e-6 of their range (≈ the run's duration), except
//! * where the difference Δt is within what the angle tolerance allows at that speed,
//!   |Δt|·|ω| ≤ tol_θ (ω: the larger reference speed at the two samples around the edge;
//!   a slow crossing is fixed by the angle only to tol_θ/|ω|);
//! * after an ambiguous count, or in a cycle where the angle turns round without changing
//!   count (a graze of a boundary that one method may resolve and the other not); the
//!   comparison resumes once both methods have recorded a new edge.
//!
//! The number of exempted samples is printed (0 on the shipped files).

use hil_models::*;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// Tolerance: fraction of each signal's range over the run.
const TOL: f64 = 1e-6;
const DT: f64 = 1e-3;

fn params_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../params")
}

/// Every rig file shipped in `params/`.
fn rig_files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(params_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.starts_with("rig_") && n.ends_with(".ron")
        })
        .collect();
    v.sort();
    assert!(v.len() >= 6, "rig files found: {v:?}");
    v
}

/// Chirp 0.5 → 20 Hz (0.3 V) on the actuator for 1.2 s, then steps to +0.2 V and −0.25 V;
/// a 3 Hz ±0.12 A current command on the load motor (through zero, reversing its torque).
fn chirp_and_steps(t: f64) -> RigInput {
    let (f0, f1, dur) = (0.5, 20.0, 1.2);
    let u1 = if t < dur {
        0.3 * (2.0 * PI * (f0 * t + (f1 - f0) * t * t / (2.0 * dur))).sin()
    } else if t < 1.35 {
        0.2
    } else {
        -0.25
    };
    RigInput {
        u1,
        u2: 0.12 * (2.0 * PI * 3.0 * t).sin(),
    }
}

/// ±5 V on the actuator (the 5 A limit, then the 24 V supply compliance as the speed
/// rises), −3 V / +4 V on the load motor, then a small command that lets the rig coast
/// down through zero speed.
fn saturating(t: f64) -> RigInput {
    let u1 = if t < 0.1 {
        5.0
    } else if t < 0.25 {
        -5.0
    } else if t < 0.32 {
        5.0
    } else {
        0.1
    };
    let u2 = if t < 0.15 {
        -3.0
    } else if t < 0.3 {
        4.0
    } else {
        0.0
    };
    RigInput { u1, u2 }
}

fn simulate(p: &RigParams, cycles: usize, input: fn(f64) -> RigInput) -> Vec<RigSensors> {
    let mut rig = Rig::new(p, &params_dir()).unwrap();
    (0..cycles)
        .map(|k| {
            rig.step(&input(k as f64 * DT), DT);
            rig.sense()
        })
        .collect()
}

fn rk4(p: &RigParams, substeps: u32) -> RigParams {
    let mut r = p.clone();
    r.integrator.method = IntegratorMethod::Rk4;
    r.integrator.substeps = Some(substeps);
    r
}

const NAMES: [&str; 11] = [
    "theta1",
    "omega1",
    "theta2",
    "omega2",
    "i1",
    "i2",
    "torque1",
    "torque2",
    "shaft_torque",
    "edge_time1",
    "edge_time2",
];

fn values(s: &RigSensors) -> [f64; 11] {
    [
        s.theta1,
        s.omega1,
        s.theta2,
        s.omega2,
        s.i1,
        s.i2,
        s.torque1,
        s.torque2,
        s.shaft_torque,
        s.edge_time1,
        s.edge_time2,
    ]
}

fn range(run: &[RigSensors], q: usize) -> f64 {
    let (lo, hi) = run
        .iter()
        .map(|s| values(s)[q])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    hi - lo
}

/// Largest |a − b| / range(b) over the continuous signals (indices 0..9), with its name.
fn worst_continuous(a: &[RigSensors], b: &[RigSensors]) -> (f64, &'static str, usize) {
    let mut worst = (0.0, "", 0);
    for (q, name) in NAMES.iter().enumerate().take(9) {
        let r = range(b, q);
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            let d = (values(x)[q] - values(y)[q]).abs();
            let rel = if r > 0.0 {
                d / r
            } else if d == 0.0 {
                0.0
            } else {
                f64::INFINITY
            };
            if rel > worst.0 {
                worst = (rel, *name, k);
            }
        }
    }
    worst
}

/// Counts and edge times of the tested run `a` against the reference `b` (rules in the
/// module documentation); returns the number of exempted samples.
fn check_encoders(label: &str, a: &[RigSensors], b: &[RigSensors], q: f64) -> usize {
    let mut exempt = 0;
    for ch in 0..2 {
        let (th, w, et) = if ch == 0 { (0, 1, 9) } else { (2, 3, 10) };
        let count = |s: &RigSensors| if ch == 0 { s.count1 } else { s.count2 };
        let tol_theta = TOL * range(b, th);
        let tol_t = TOL * range(b, et);
        let mut stale = false;
        for k in 0..a.len() {
            let (sa, sb) = (&a[k], &b[k]);
            let theta = values(sb)[th];
            let near_boundary = {
                let f = theta / q;
                (f - f.round()).abs() * q <= tol_theta
            };
            if count(sa) != count(sb) {
                assert!(
                    near_boundary,
                    "{label}: encoder {} count {} vs reference {} at cycle {k}, θ = {theta} \
                     is {} rad from a boundary (tolerance {tol_theta})",
                    ch + 1,
                    count(sa),
                    count(sb),
                    ((theta / q) - (theta / q).round()).abs() * q
                );
                exempt += 1;
                stale = true;
                continue;
            }
            let (ea, eb) = (values(sa)[et], values(sb)[et]);
            if k > 0 {
                let (pa, pb) = (values(&a[k - 1])[et], values(&b[k - 1])[et]);
                if stale && ea != pa && eb != pb {
                    stale = false; // both recorded a new edge
                }
            }
            if stale {
                exempt += 1;
                continue;
            }
            if (ea - eb).abs() > tol_t {
                let turned = k > 0 && values(&b[k - 1])[w] * values(sb)[w] <= 0.0;
                let same_count = k > 0 && count(&b[k - 1]) == count(sb);
                // An edge crossed at speed ω is fixed by the angle only to tol_θ/|ω|.
                let speed = values(sb)[w].abs().max(if k > 0 {
                    values(&b[k - 1])[w].abs()
                } else {
                    0.0
                });
                if (ea - eb).abs() * speed <= tol_theta {
                    exempt += 1;
                    continue;
                }
                assert!(
                    turned && same_count,
                    "{label}: encoder {} edge time {ea} vs reference {eb} at cycle {k} \
                     (tolerance {tol_t} s)",
                    ch + 1
                );
                exempt += 1;
                stale = true;
            }
        }
    }
    exempt
}

/// Number of sign changes of ω1 over the run (the runs must reverse through zero).
fn reversals(run: &[RigSensors]) -> usize {
    run.windows(2)
        .filter(|w| w[0].omega1.signum() != w[1].omega1.signum())
        .count()
}

fn compare_all(
    files: &[(String, RigParams)],
    cycles: usize,
    input: fn(f64) -> RigInput,
    n_ref: u32,
) {
    for (label, p) in files {
        let ref1 = simulate(&rk4(p, n_ref), cycles, input);
        let ref2 = simulate(&rk4(p, 2 * n_ref), cycles, input);
        let new = simulate(p, cycles, input);
        let (spread, what, at) = worst_continuous(&ref1, &ref2);
        assert!(
            spread <= 0.25 * TOL,
            "{label}: the reference is not converged: RK4 with {n_ref} and {} substeps differ \
             by {spread:.2e} of the range of {what} at cycle {at}",
            2 * n_ref
        );
        let (err, what, at) = worst_continuous(&new, &ref2);
        let q = Encoder::new(&p.encoder).q();
        let exempt = check_encoders(label, &new, &ref2, q);
        let edge_err = (9..11)
            .map(|e| {
                let r = range(&ref2, e);
                new.iter()
                    .zip(&ref2)
                    .map(|(x, y)| (values(x)[e] - values(y)[e]).abs() / r)
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        eprintln!(
            "{label}: worst {err:.2e} of range ({what}, cycle {at}), edge times {edge_err:.2e}; \
             reference spread {spread:.2e}; {} reversals of ω1; {exempt} exempted encoder samples",
            reversals(&ref2)
        );
        assert!(
            err <= TOL,
            "{label}: {what} differs from the reference by {err:.2e} of its range at cycle {at} \
             (tolerance {TOL:e})"
        );
        // The runs exercise what they claim: motion through zero speed.
        assert!(reversals(&ref2) >= 2, "{label}: ω1 did not reverse");
    }
}

fn shipped() -> Vec<(String, RigParams)> {
    rig_files()
        .into_iter()
        .map(|f| {
            let p = RigParams::load(&f).unwrap();
            assert_eq!(p.integrator.method, IntegratorMethod::Exponential);
            (f.file_name().unwrap().to_string_lossy().into_owned(), p)
        })
        .collect()
}

#[test]
fn chirp_steps_and_load_current_reversals_match_rk4_on_every_rig_file() {
    // Smooth right-hand side apart from zero-speed friction: N = 2000 (h = 0.5 µs).
    let mut files = shipped();
    // Plus the rigid-coupling path (both motors on one inertia), from the paper's rig.
    let mut rigid = RigParams::load(&params_dir().join("rig_emulated_load.ron")).unwrap();
    rigid.coupling = CouplingParams::Rigid;
    files.push(("rig_emulated_load.ron with a rigid coupling".into(), rigid));
    compare_all(&files, 1500, chirp_and_steps, 2000);
}

#[test]
fn saturating_commands_match_rk4_on_every_rig_file() {
    // Current limit and supply compliance engage on both amplifiers: N = 8000 (h = 0.125 µs).
    let files = shipped();
    // The runs saturate: the actuator current reaches the 5 A limit, and the supply
    // compliance (24 V) holds it below the command at speed.
    let p = &files[0].1;
    let run = simulate(p, 120, saturating);
    let lim = p.actuator_amp.i_limit.min(p.actuator.i_max);
    assert!(run.iter().any(|s| (s.i1 - lim).abs() < 1e-3 * lim));
    assert!(run[90].i1 < 0.8 * lim, "compliance: i1 = {}", run[90].i1);
    compare_all(&files, 450, saturating, 8000);
}
