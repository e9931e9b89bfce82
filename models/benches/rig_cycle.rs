//! One 1 kHz rig cycle (sense + step) of the paper's rigs with the 8 mm steel shaft, with
//! both integration methods: `Rk4` (the reference, ≈ 450 substeps) and `Exponential` (the
//! default).
//!
//! * `rig_cycle_1khz/<file>/…`: ±0.5 V square wave on the actuator (period 100 cycles, so
//!   the shaft reverses through zero speed every 50 cycles) and −0.2 × that on the
//!   load-motor amplifier.
//! * `paper_graph_1khz/…`, `quickstart_graph_1khz/…`: the rig inputs of the experiments of
//!   `graphs/paper_emulated_load.ron` and `graphs/quickstart.ron` (their stimulus on the
//!   actuator, their load model driving the load motor, clamped as the sim-rig driver
//!   does), recorded once in closed loop and replayed; an iteration is the whole run of
//!   the rig's sense + step (8000 / 10 000 cycles): the time per cycle is 1/throughput.
//!
//! Set `RIG_BENCH_STATS=1` to print the exponential method's work per cycle, the spread of
//! single-cycle times of a fresh rig (first use of its propagators included) and, for the
//! graphs, the mean cycle with each cycle timed as the minimum over 5 identical runs (what
//! preemption by other processes adds to whole-run timings is then gone).

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use hil_models::emulation::{EmulationInput, Emulator, EmulatorRig, LawSpec};
use hil_models::{
    IntegratorMethod, IntegratorStats, Rig, RigInput, RigParams, SignalSpec, load_spec_file,
};
use std::hint::black_box;
use std::path::Path;

/// An experiment of a graph file, copied from it (the bench cannot read graphs: models has
/// no dependency on the runtime): rig file, actuator stimulus, load model.
struct Graph {
    name: &'static str,
    rig: &'static str,
    td: &'static str,
    law: &'static str,
    load: &'static str,
    seconds: f64,
}

const GRAPHS: [Graph; 2] = [
    Graph {
        name: "paper_graph_1khz",
        rig: "rig_emulated_load_noisy.ron",
        td: "Sum([Chirp(f0: 0.5, f1: 20.0, duration: 6.0, amplitude: 0.2), \
             Step(time: 6.0, amplitude: 0.25), Step(time: 6.5, amplitude: -0.5), \
             Step(time: 7.0, amplitude: 0.25)])",
        law: "ModelFollowing(estimator: Observer(bandwidth_hz: 40.0), bandwidth_hz: 40.0)",
        load: "parker_rotor.ron",
        seconds: 8.0,
    },
    Graph {
        name: "quickstart_graph_1khz",
        rig: "rig_emulated_load.ron",
        td: "Chirp(f0: 0.5, f1: 20.0, duration: 10.0, amplitude: 1.0, offset: 0.5)",
        law: "InverseDynamics(estimator: FilteredDifference(cutoff_hz: 80.0))",
        load: "fan.ron",
        seconds: 10.0,
    },
];

/// The rig inputs of `g`'s closed loop, one per 1 ms cycle, as the sim-rig driver applies
/// them (the load model's current command through the amplifier gain, both clamped to the
/// amplifier limits).
fn closed_loop_inputs(g: &Graph, dir: &Path) -> Vec<RigInput> {
    let p = RigParams::load(&dir.join(g.rig)).unwrap();
    let mut rig = Rig::new(&p, dir).unwrap();
    let td: SignalSpec = ron::from_str(g.td).unwrap();
    let mut td = td.build(dir).unwrap();
    let law: LawSpec = ron::from_str(g.law).unwrap();
    let load = load_spec_file(&dir.join("../loads").join(g.load)).unwrap();
    let er = EmulatorRig::from_rig(&p, 1e-3).unwrap();
    let mut emu = Emulator::new(&law, load.build(dir).unwrap(), er);
    let (a1, a2) = (&p.actuator_amp, p.load_motor_amp.as_ref().unwrap());
    let (u1_max, u2_max) = (a1.i_limit / a1.gain, a2.i_limit / a2.gain);
    (0..(g.seconds * 1e3) as usize)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let s = rig.sense();
            let i2 = emu
                .step(&EmulationInput {
                    t,
                    count1: s.count1,
                    count2: s.count2,
                    i1: s.i1,
                    edge_time2: s.edge_time2,
                })
                .i;
            let input = RigInput {
                u1: td.value(t).clamp(-u1_max, u1_max),
                u2: (i2 / a2.gain).clamp(-u2_max, u2_max),
            };
            rig.step(&input, 1e-3);
            input
        })
        .collect()
}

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

/// Prints the exponential method's work per cycle.
fn print_work(label: &str, s: &IntegratorStats) {
    let n = s.cycles as f64;
    eprintln!(
        "{label}: {} cycles, {:.2} substeps, {:.2} rejected, {:.1} evaluations per cycle; {} exponentials, {} events",
        s.cycles,
        s.substeps as f64 / n,
        s.rejected as f64 / n,
        s.evaluations as f64 / n,
        s.exponentials,
        s.events
    );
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
            if std::env::var_os("RIG_BENCH_STATS").is_some()
                && method != IntegratorMethod::Rk4
                && rig.stats().cycles > 0
            {
                print_work(file, &rig.stats());
            }
        }
    }
}

/// The graphs' experiments replayed: one iteration is a whole run (8 s, 10 s of cycles) of a
/// fresh, prepared rig (set up untimed); the throughput is in cycles, so that
/// 1/throughput is the mean time of one cycle over the run.
fn bench_graphs(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../params");
    for g in &GRAPHS {
        let inputs = closed_loop_inputs(g, &dir);
        let mut group = c.benchmark_group(g.name);
        group.sample_size(10);
        group.throughput(Throughput::Elements(inputs.len() as u64));
        for method in [IntegratorMethod::Rk4, IntegratorMethod::Exponential] {
            let mut p = RigParams::load(&dir.join(g.rig)).unwrap();
            p.integrator.method = method;
            let fresh = || {
                let mut r = Rig::new(&p, &dir).unwrap();
                r.prepare(1e-3);
                r
            };
            let run = |mut rig: Rig| {
                for input in &inputs {
                    black_box(rig.sense());
                    rig.step(black_box(input), 1e-3);
                }
                rig
            };
            let label = match method {
                IntegratorMethod::Rk4 => "rk4",
                IntegratorMethod::Exponential => "exponential",
            };
            group.bench_function(format!("{}/{label}", g.rig), |b| {
                b.iter_batched(fresh, run, BatchSize::PerIteration)
            });
            if std::env::var_os("RIG_BENCH_STATS").is_some() {
                // Each cycle's time: the minimum over 5 identical runs (no preemption).
                let mut best = vec![f64::INFINITY; inputs.len()];
                let mut stats = None;
                for _ in 0..5 {
                    let mut rig = fresh();
                    for (k, input) in inputs.iter().enumerate() {
                        let t0 = std::time::Instant::now();
                        black_box(rig.sense());
                        rig.step(black_box(input), 1e-3);
                        best[k] = best[k].min(t0.elapsed().as_secs_f64() * 1e6);
                    }
                    stats = Some(rig.stats());
                }
                let mean = best.iter().sum::<f64>() / best.len() as f64;
                let max = best.iter().cloned().fold(0.0, f64::max);
                eprintln!(
                    "{} {} {label}: mean cycle {mean:.2} µs, largest {max:.1} µs (each cycle the minimum over 5 runs)",
                    g.name, g.rig
                );
                if method != IntegratorMethod::Rk4 {
                    print_work(&format!("{} {}", g.name, g.rig), &stats.unwrap());
                }
            }
        }
        group.finish();
    }
}

criterion_group!(benches, bench, bench_graphs);
criterion_main!(benches);
