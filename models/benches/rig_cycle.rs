//! One 1 kHz rig cycle (sense + step) of the paper's rigs with the 8 mm steel shaft, with
//! both integration methods: `Rk4` (the reference, ≈ 450 substeps) and `Exponential` (the
//! default).
//!
//! Stimulus: ±0.5 V square wave on the actuator (period 100 cycles, so the shaft reverses
//! through zero speed every 50 cycles) and −0.2 × that on the load-motor amplifier. Set
//! `RIG_BENCH_STATS=1` to print the exponential method's work per cycle.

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
