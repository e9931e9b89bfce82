//! The worst-case searches behind docs/emulation.md (ignored: minutes of CPU). Run with
//! `cargo test --release -p hil-models --test worst_case_search -- --ignored --nocapture`;
//! each prints its ten worst points and writes out/search_<name>.csv.

mod common;
use common::*;
use hil_models::emulation::LawSpec;
use hil_models::emulation::search::{Outcome, Pair, Perturbation, goal_score};
use std::io::Write;

fn report(name: &str, outs: &[Outcome]) {
    let dir = params().join("../out");
    std::fs::create_dir_all(&dir).unwrap();
    let mut f = std::fs::File::create(dir.join(format!("search_{name}.csv"))).unwrap();
    writeln!(f, "{},rms_pct,max_pct", Perturbation::NAMES.join(",")).unwrap();
    for o in outs {
        let v: Vec<String> = o
            .perturbation
            .0
            .iter()
            .map(|x| format!("{:.3}", x))
            .collect();
        writeln!(
            f,
            "{},{:.4},{:.4}",
            v.join(","),
            o.error.rms_pct,
            o.error.max_pct
        )
        .unwrap();
    }
    let mut sorted = outs.to_vec();
    sorted.sort_by(|a, b| goal_score(&b.error).total_cmp(&goal_score(&a.error)));
    eprintln!("{name}: {} points", outs.len());
    for o in sorted.iter().take(10) {
        eprintln!(
            "  RMS {:.3} %  max {:.3} %  | {}",
            o.error.rms_pct, o.error.max_pct, o.perturbation
        );
    }
}

fn laws() -> Vec<(&'static str, LawSpec)> {
    let only = std::env::var("LAW").ok();
    [
        ("mf", model_following()),
        ("id", inverse_dynamics()),
        ("idss", inverse_dynamics_stick_slip()),
        ("amf", adaptive()),
        ("amfkt", adaptive_measured_kt()),
    ]
    .into_iter()
    .filter(|(n, _)| only.as_deref().is_none_or(|o| o == *n))
    .collect()
}

fn pairs() -> Vec<(&'static str, Pair)> {
    let only = std::env::var("PAIR").ok();
    let mut v = Vec::new();
    if only.as_deref().is_none_or(|o| o == "paper") {
        v.push(("paper", paper()));
    }
    if only.as_deref().is_none_or(|o| o == "fan") {
        v.push(("fan", fan()));
    }
    // The ends of the emulated-inertia range, only when asked for.
    if only.as_deref() == Some("ends") {
        v.push(("inertia0.2", inertia(0.2)));
        v.push(("inertia20", inertia(20.0)));
    }
    v
}

/// The issue's box: ±10 % on J, B, Kt, ±20 % on Coulomb of both motors (the shaft's
/// stiffness is used by no law, so it is left at 0): 256 corners, 64 random points, then a
/// coordinate search from the worst.
#[test]
#[ignore = "minutes of CPU; docs/emulation.md"]
fn full_box() {
    let mut bound = Perturbation::issue_box();
    bound.0[8] = 0.0;
    let mut cands = Perturbation::corners(&bound);
    cands.extend(Perturbation::random(&bound, 64, 0x5eed));
    for (pn, pair) in pairs() {
        for (ln, law) in laws() {
            let outs = pair
                .worst_case(&law, &cands, Some(&bound), 2, goal_score)
                .unwrap();
            report(&format!("full_{pn}_{ln}"), &outs);
        }
    }
}

/// Errors common to both motors up to the issue's box (Kt: ±KT %, default 10), differences
/// between them up to ±DIFF % (default 2) on J, B, Kt and Coulomb: 256 corners + 32 random
/// points.
#[test]
#[ignore = "minutes of CPU; docs/emulation.md"]
fn common_mode_box() {
    let env = |k: &str, d: f64| std::env::var(k).map(|v| v.parse().unwrap()).unwrap_or(d);
    let d = env("DIFF", 2.0) / 100.0;
    let kt = env("KT", 10.0) / 100.0;
    let common = [0.1, 0.1, kt, 0.2];
    let diff = [d, d, d, d];
    let mut cands = Perturbation::common_differential_corners(common, diff);
    for k in 0..32u64 {
        let u = |i: u64| 2.0 * hil_models::random::hash_uniform(0xc0de, 8 * k + i) - 1.0;
        let c = [0, 1, 2, 3].map(|i| u(i) * common[i as usize]);
        let df = [4, 5, 6, 7].map(|i| u(i) * d);
        cands.push(Perturbation::common_differential(c, df, 0.0));
    }
    for (pn, pair) in pairs() {
        for (ln, law) in laws() {
            let outs = pair.worst_case(&law, &cands, None, 0, goal_score).unwrap();
            report(
                &format!(
                    "common_kt{}_d{}_{pn}_{ln}",
                    (kt * 100.0).round(),
                    (d * 100.0).round()
                ),
                &outs,
            );
        }
    }
}
