//! One 1 kHz rig cycle (sense + step) of the paper's rig with the 8 mm steel shaft.

use criterion::{Criterion, criterion_group, criterion_main};
use hil_models::{Rig, RigInput, RigParams};
use std::hint::black_box;
use std::path::Path;

fn bench(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../params");
    for file in ["rig_real_load.ron", "rig_emulated_load.ron"] {
        let p = RigParams::load(&dir.join(file)).unwrap();
        let mut rig = Rig::new(&p, &dir).unwrap();
        let substeps = rig.substeps(1e-3);
        let mut k = 0u64;
        c.bench_function(
            &format!("rig_cycle_1khz/{file} ({substeps} substeps)"),
            |b| {
                b.iter(|| {
                    k += 1;
                    let u = if (k / 50).is_multiple_of(2) {
                        0.5
                    } else {
                        -0.5
                    };
                    let s = rig.sense();
                    rig.step(
                        black_box(&RigInput {
                            u1: u,
                            u2: -0.2 * u,
                        }),
                        1e-3,
                    );
                    black_box(s)
                })
            },
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
