//! Encoder counting and stimulus signals.

use hil_models::encoder::QuadratureDecoder;
use hil_models::random::Lfsr;
use hil_models::signal::chirp_phase;
use hil_models::*;
use std::f64::consts::PI;
use std::path::Path;

fn enc() -> Encoder {
    Encoder::new(&EncoderParams::default())
}

#[test]
fn counts_are_floor_of_angle_over_q_in_both_directions_and_across_wrap() {
    let e = enc();
    assert_eq!(e.counts_per_rev(), 2000);
    assert_eq!(e.q(), 2.0 * PI / 2000.0);
    let q = e.q();
    // Exact: the count is floor(θ/q) for angles on both sides of 0 and over many revolutions.
    let mut s = 12345u64;
    for _ in 0..20_000 {
        let th =
            (hil_models::random::splitmix64(&mut s) as f64 / u64::MAX as f64 - 0.5) * 200.0 * PI;
        assert_eq!(e.count(th), (th / q).floor() as i64, "θ = {th}");
    }
    // Across the revolution wrap (θ = 2π k ± ε) and at zero.
    for k in -3i64..=3 {
        let th = 2.0 * PI * k as f64;
        for d in [-1e-9, 0.0, 1e-9] {
            assert_eq!(e.count(th + d), ((th + d) / q).floor() as i64);
        }
    }
    assert_eq!(e.count(-1e-12), -1);
    assert_eq!(e.count(0.0), 0);
    assert_eq!(e.count(q * 0.999_999), 0);
}

#[test]
fn quadrature_decoder_reproduces_the_count_both_ways() {
    let e = enc();
    let q = e.q();
    let mut dec = QuadratureDecoder::new(e.count(0.0));
    // Sweep forward over 2.5 revolutions, back to −1.5 revolutions, forward again, with
    // steps smaller than q (no missed edges).
    let mut th = 0.0;
    let mut path = Vec::new();
    let step = 0.37 * q;
    while th < 5.0 * PI {
        th += step;
        path.push(th);
    }
    while th > -3.0 * PI {
        th -= step;
        path.push(th);
    }
    while th < 0.5 {
        th += step;
        path.push(th);
    }
    let (a, b) = e.channels(0.0);
    dec.update(a, b);
    let mut index_pulses = 0;
    let mut prev_index = e.index(0.0);
    for &th in &path {
        let (a, b) = e.channels(th);
        assert_eq!(dec.update(a, b), e.count(th), "θ = {th}");
        let idx = e.index(th);
        if idx && !prev_index {
            index_pulses += 1;
        }
        prev_index = idx;
    }
    assert!(index_pulses >= 5, "index seen {index_pulses} times");
}

#[test]
fn register_wrap_unwraps() {
    let e = enc();
    let mut full = 65_530i64;
    let q = e.q();
    for k in 0..40 {
        let th = (65_530 + k) as f64 * q + 0.5 * q;
        let c = e.count(th);
        let reg = Encoder::register(c, 16);
        assert!(reg < 65_536);
        full = Encoder::unwrap_register(full, reg, 16);
        assert_eq!(full, c);
    }
    assert_eq!(Encoder::register(-1, 16), 65_535);
    assert_eq!(Encoder::unwrap_register(0, 65_535, 16), -1);
}

#[test]
fn edge_time_interpolates_the_crossing() {
    let e = enc();
    let q = e.q();
    let t = e.edge_time(0.5 * q, 1.0, 1.5 * q, 2.0).unwrap();
    assert!((t - 1.5).abs() < 1e-12);
    let t = e.edge_time(1.5 * q, 1.0, 0.5 * q, 2.0).unwrap(); // backwards crosses q at 1.5
    assert!((t - 1.5).abs() < 1e-12);
    assert!(e.edge_time(0.2 * q, 0.0, 0.8 * q, 1.0).is_none());
}

fn build(spec: SignalSpec) -> Signal {
    spec.validate().unwrap();
    spec.build(Path::new(".")).unwrap()
}

#[test]
fn basic_signals() {
    let mut s = build(SignalSpec::Step {
        time: 1.0,
        amplitude: 2.0,
        offset: 0.5,
    });
    assert_eq!((s.value(0.999), s.value(1.0)), (0.5, 2.5));
    let mut r = build(SignalSpec::Ramp {
        slope: 2.0,
        start: 1.0,
        end: Some(2.0),
        offset: 1.0,
    });
    assert_eq!((r.value(0.0), r.value(1.5), r.value(5.0)), (1.0, 2.0, 3.0));
    let mut sn = build(SignalSpec::Sine {
        amplitude: 2.0,
        freq_hz: 5.0,
        phase_deg: 90.0,
        offset: 0.0,
    });
    assert!((sn.value(0.0) - 2.0).abs() < 1e-12 && (sn.value(0.2) - 2.0).abs() < 1e-9);
    let mut sq = build(SignalSpec::Square {
        amplitude: 1.0,
        freq_hz: 10.0,
        duty: 0.25,
        offset: 0.0,
    });
    assert_eq!(
        (sq.value(0.01), sq.value(0.03), sq.value(0.101)),
        (1.0, -1.0, 1.0)
    );
}

#[test]
fn chirps_sweep_linear_and_log() {
    // Instantaneous frequency = dφ/dt / 2π, checked by finite differences.
    for log in [false, true] {
        let (f0, f1, d) = (1.0, 100.0, 10.0);
        for tau in [0.0, 2.5, 5.0, 9.99] {
            let h = 1e-6;
            let f = (chirp_phase(f0, f1, d, log, tau + h) - chirp_phase(f0, f1, d, log, tau))
                / h
                / (2.0 * PI);
            let expect = if log {
                f0 * (f1 / f0).powf(tau / d)
            } else {
                f0 + (f1 - f0) * tau / d
            };
            // Tolerance: 1e-4 relative (finite-difference error).
            assert!(
                (f / expect - 1.0).abs() < 1e-4,
                "log={log} τ={tau}: {f} vs {expect}"
            );
        }
    }
    let mut c = build(SignalSpec::Chirp {
        f0: 1.0,
        f1: 10.0,
        duration: 1.0,
        amplitude: 1.0,
        offset: 0.2,
        log: true,
        repeat: false,
    });
    assert_eq!(c.value(2.0), 0.2);
}

#[test]
fn multisine_has_energy_only_in_its_bins() {
    let mut m = build(SignalSpec::Multisine {
        freqs_hz: vec![3.0, 7.0],
        amplitude: 1.0,
        phases: signal::MultisinePhases::Schroeder,
        offset: 0.0,
    });
    let n = 1000;
    let x: Vec<f64> = (0..n).map(|k| m.value(k as f64 * 1e-3)).collect();
    let dft = |f: f64| {
        x.iter()
            .enumerate()
            .map(|(k, v)| Complex::from_polar(*v, -2.0 * PI * f * k as f64 * 1e-3))
            .sum::<Complex>()
            .norm()
            * 2.0
            / n as f64
    };
    assert!((dft(3.0) - 1.0).abs() < 1e-9 && (dft(7.0) - 1.0).abs() < 1e-9);
    assert!(dft(5.0) < 1e-9);
}

#[test]
fn prbs_is_maximal_length_seeded_and_deterministic() {
    for order in 2..=12 {
        let mut l = Lfsr::new(order, 99);
        let first: Vec<bool> = (0..l.period()).map(|_| l.next_bit()).collect();
        let second: Vec<bool> = (0..l.period()).map(|_| l.next_bit()).collect();
        assert_eq!(first, second, "order {order} period");
        // Maximal length: 2^(n−1) ones per period and no shorter period.
        assert_eq!(
            first.iter().filter(|b| **b).count() as u64,
            1u64 << (order - 1)
        );
        let p = l.period() as usize;
        for d in 1..p {
            if p.is_multiple_of(d) {
                assert!(
                    (0..p).any(|k| first[k] != first[(k + d) % p]),
                    "order {order} has period {d}"
                );
            }
        }
    }
    let spec = SignalSpec::Prbs {
        seed: 5,
        amplitude: 1.0,
        bit_time: 0.01,
        order: 10,
        offset: 0.0,
    };
    let mut a = build(spec.clone());
    let mut b = build(spec);
    let va: Vec<u64> = (0..500)
        .map(|k| a.value(k as f64 * 1e-3).to_bits())
        .collect();
    // Different call pattern (backwards jump) gives the same values: a function of t.
    let _ = b.value(3.0);
    let vb: Vec<u64> = (0..500)
        .map(|k| b.value(k as f64 * 1e-3).to_bits())
        .collect();
    assert_eq!(va, vb);
    let mut c = build(SignalSpec::Prbs {
        seed: 6,
        amplitude: 1.0,
        bit_time: 0.01,
        order: 10,
        offset: 0.0,
    });
    let vc: Vec<u64> = (0..500)
        .map(|k| c.value(k as f64 * 1e-3).to_bits())
        .collect();
    assert_ne!(va, vc, "the seed changes the sequence");
}

#[test]
fn table_signal_and_load_from_csv() {
    let dir = std::env::temp_dir().join(format!("hil-models-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("sig.csv"), "t,value\n0,0\n1,10\n2,0\n").unwrap();
    let mut s = SignalSpec::Table {
        path: "sig.csv".into(),
        periodic: false,
    }
    .build(&dir)
    .unwrap();
    assert_eq!(
        (s.value(-1.0), s.value(0.5), s.value(1.5), s.value(9.0)),
        (0.0, 5.0, 5.0, 0.0)
    );
    let mut p = SignalSpec::Table {
        path: "sig.csv".into(),
        periodic: true,
    }
    .build(&dir)
    .unwrap();
    assert_eq!(p.value(2.5), 5.0);
    let spec = LoadSpec::Sum(vec![
        LoadSpec::Inertia { j: 1e-6, b: 0.0 },
        LoadSpec::Active(ActiveTorque::Table {
            path: "sig.csv".into(),
            periodic: false,
        }),
    ]);
    let mut l = spec.build(&dir).unwrap();
    assert_eq!(l.inertia(), 1e-6);
    assert_eq!(l.torque(0.5, 0.0, 0.0), 5.0);
    let e = SignalSpec::Table {
        path: "missing.csv".into(),
        periodic: false,
    }
    .build(&dir)
    .unwrap_err();
    assert!(e.to_string().contains("missing.csv:1:1"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn loads_follow_their_equations() {
    let d = Path::new(".");
    let mut fan = LoadSpec::Fan {
        j: 1e-6,
        b1: 2.0,
        b2: 3.0,
    }
    .build(d)
    .unwrap();
    assert_eq!(fan.torque(0.0, 0.0, -2.0), -2.0 * 2.0 - 3.0 * 4.0); // ω|ω| opposes motion both ways
    let mut fr = LoadSpec::Friction {
        coulomb: 1.0,
        stribeck: 0.5,
        stribeck_speed: 0.1,
        viscous: 0.0,
        smooth_speed: 1e-3,
    }
    .build(d)
    .unwrap();
    assert!(
        (fr.torque(0.0, 0.0, 0.02) - 1.5).abs() < 0.03
            && (fr.torque(0.0, 0.0, -10.0) + 1.0).abs() < 1e-9
    );
    let w = LoadSpec::Wheel {
        radius: 0.3,
        mass: 400.0,
        cd_a: 0.6,
        crr: 0.01,
        rho: 1.2,
        g: 9.81,
        grade: 0.0,
        j_wheel: 0.5,
        smooth_speed: 0.01,
    };
    assert!((w.inertia() - (0.5 + 400.0 * 0.09)).abs() < 1e-12);
    let mut wl = w.build(d).unwrap();
    let v = 20.0; // m/s at ω = v/r
    let expect = (0.5 * 1.2 * 0.6 * v * v + 0.01 * 400.0 * 9.81) * 0.3;
    assert!((wl.torque(0.0, 0.0, v / 0.3) - expect).abs() < 1e-9 * expect);
    let mut eng = LoadSpec::Active(ActiveTorque::Engine {
        mean: 1.0,
        amplitude: 0.5,
        cylinders: 4,
        strokes: 4,
        phase_deg: 0.0,
    })
    .build(d)
    .unwrap();
    // 4-cylinder 4-stroke: 2 firings per revolution; the load torque is minus the engine torque.
    assert!(
        (eng.torque(0.0, 0.0, 0.0) + 1.5).abs() < 1e-12
            && (eng.torque(0.0, PI / 2.0, 0.0) + 0.5).abs() < 1e-12
    );
}
