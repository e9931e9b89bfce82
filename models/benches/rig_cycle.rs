//! One 1 kHz rig cycle (sense + step) of the paper's rigs with the 8 mm steel shaft, with
//! both integration methods: `Rk4` (the reference, ≈ 450 substeps) and `Exponential` (the
//! default).
//!
//! Stimulus: ±0.5 V square wave on the actuator (period 100 cycles, so the shaft reverses
//! through zero speed every 50 cycles) and −0.2 × that on the load-motor amplifier. Set
//! `RIG_BENCH_STATS=1` to print the exponential method's work per cycle and the spread of
//! single-cycle times of a fresh rig (first use of its propagators included).

use criterion::{Criterion, criterion_group, criterion_main};
use hil_models::{IntegratorMethod, Rig, RigInput, RigParams};
use std::hint::black_box;
use std::path::Path;

fn input(k: u64) -> RigInput {
    let u = if (k / 50).is_multiple_of(2) {
        0.5
    } else {
        -0.5
    };
    RigInput {
        u1: u,
        u2: -0.2 * u,
    }
}

/// Single-cycle times (µs) of a fresh rig over `n` cycles: the work of a cycle is
/// deterministic, so each cycle's time is the minimum over 5 identical runs (this removes
/// preemption by other processes). Returns the median, the largest over the first 1000
/// cycles (first use of the propagators included, unless `prepare`d) and the largest after
/// them.
fn spread(p: &RigParams, dir: &Path, n: u64, prepare: bool) -> (f64, f64, f64) {
    let mut best = vec![f64::INFINITY; n as usize];
    for _ in 0..5 {
        let mut rig = Rig::new(p, dir).unwrap();
        if prepare {
            rig.prepare(1e-3);
        }
        for k in 1..=n {
            let t0 = std::time::Instant::now();
            black_box(rig.sense());
            rig.step(black_box(&input(k)), 1e-3);
            let t = t0.elapsed().as_secs_f64() * 1e6;
            best[(k - 1) as usize] = best[(k - 1) as usize].min(t);
        }
    }
    let cold = best[..1000].iter().cloned().fold(0.0, f64::max);
    let warm = best[1000..].iter().cloned().fold(0.0, f64::max);
    let mut sorted = best.clone();
    sorted.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (sorted[sorted.len() / 2], cold, warm)
}

fn bench(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../params");
    for file in [
        "rig_emulated_load.ron",
        "rig_emulated_load_noisy.ron",
        "rig_real_load.ron",
    ] {
        for method in [IntegratorMethod::Rk4, IntegratorMethod::Exponential] {
            let mut p = RigParams::load(&dir.join(file)).unwrap();
            p.integrator.method = method;
            let mut rig = Rig::new(&p, &dir).unwrap();
            let label = match method {
                IntegratorMethod::Rk4 => format!("rk4 ({} substeps)", rig.substeps(1e-3)),
                IntegratorMethod::Exponential => "exponential".to_string(),
            };
            let mut k = 0u64;
            c.bench_function(&format!("rig_cycle_1khz/{file}/{label}"), |b| {
                b.iter(|| {
                    k += 1;
                    let s = rig.sense();
                    rig.step(black_box(&input(k)), 1e-3);
                    black_box(s)
                })
            });
            if std::env::var_os("RIG_BENCH_STATS").is_some() {
                for prepare in [false, true] {
                    let (median, cold, warm) = spread(&p, &dir, 3000, prepare);
                    eprintln!(
                        "{file} {label}{}: single cycles of a fresh rig: median {median:.1} µs, largest {cold:.1} µs in cycles 1-1000, {warm:.1} µs in cycles 1001-3000",
                        if prepare { " after prepare(1e-3)" } else { "" }
                    );
                }
            }
            if std::env::var_os("RIG_BENCH_STATS").is_some() && method != IntegratorMethod::Rk4 {
                let s = rig.stats();
                let n = s.cycles as f64;
                eprintln!(
                    "{file}: {} cycles, {:.2} substeps, {:.2} rejected, {:.1} evaluations per cycle; {} exponentials, {} events",
                    s.cycles,
                    s.substeps as f64 / n,
                    s.rejected as f64 / n,
                    s.evaluations as f64 / n,
                    s.exponentials,
                    s.events
                );
            }
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
