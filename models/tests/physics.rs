//! Time-domain checks of the rig plant against closed-form solutions, with both
//! integration methods (the exponential default and the RK4 reference).

use hil_models::*;
use std::path::{Path, PathBuf};

fn params_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../params")
}

fn no_coulomb() -> MotorParams {
    MotorParams {
        coulomb: 0.0,
        ..MotorParams::pittman_9232()
    }
}

const METHODS: [IntegratorMethod; 2] = [IntegratorMethod::Exponential, IntegratorMethod::Rk4];

fn with_method(mut p: RigParams, m: IntegratorMethod) -> RigParams {
    p.integrator.method = m;
    p
}

fn rig_params(coupling: CouplingParams, load: LoadSpec) -> RigParams {
    RigParams {
        actuator: no_coulomb(),
        actuator_amp: AmplifierParams::pa228(),
        coupling,
        load_motor: None,
        load_motor_amp: None,
        load: Some(load),
        encoder: EncoderParams::default(),
        noise: NoiseParams::default(),
        integrator: IntegratorParams::default(),
        shaft: Default::default(),
    }
}

#[test]
fn current_drive_step_response_matches_first_order_solution() {
    let load = LoadSpec::Inertia {
        j: 2.0e-6,
        b: 1.0e-6,
    };
    for method in METHODS {
        let p = with_method(rig_params(CouplingParams::Rigid, load.clone()), method);
        let mut rig = Rig::new(&p, Path::new(".")).unwrap();
        let i = 0.01; // A, commanded through the PA228 at 1 A/V
        // Current loop already settled at i (the step is in the torque, not in the current loop).
        rig.set_state(RigState {
            i1: i,
            ..Default::default()
        });
        let (kt, j, b) = (p.actuator.kt, p.actuator.j + 2.0e-6, p.actuator.b + 1.0e-6);
        let dt = 1e-3;
        let mut worst = 0.0f64;
        for k in 1..=3000 {
            rig.step(&RigInput { u1: i, u2: 0.0 }, dt);
            let t = k as f64 * dt;
            let s = rig.sense();
            assert_eq!(s.t, rig.time());
            let exact = kt * i / b * (1.0 - (-b * t / j).exp());
            worst = worst.max(((s.omega1 - exact) / exact).abs());
        }
        // Tolerance: 0.1 % relative at every sample (observed ~1e-10).
        assert!(worst < 1e-3, "{method:?}: relative error {worst}");
    }
}

#[test]
fn fan_steady_state_matches_quadratic_root() {
    let (b1, b2) = (1.0e-6, 2.0e-6);
    let load = LoadSpec::Fan { j: 3.0e-6, b1, b2 };
    for method in METHODS {
        let p = with_method(rig_params(CouplingParams::Rigid, load.clone()), method);
        let mut rig = Rig::new(&p, Path::new(".")).unwrap();
        let i = 0.5;
        rig.set_state(RigState {
            i1: i,
            ..Default::default()
        });
        for _ in 0..1000 {
            rig.step(&RigInput { u1: i, u2: 0.0 }, 1e-3);
        }
        let b1t = b1 + p.actuator.b; // all linear friction on the shaft
        let t = p.actuator.kt * i;
        let exact = (-b1t + (b1t * b1t + 4.0 * b2 * t).sqrt()) / (2.0 * b2);
        let w = rig.sense().omega1;
        // Tolerance: 0.1 % relative.
        assert!(
            ((w - exact) / exact).abs() < 1e-3,
            "{method:?}: ω = {w}, expected {exact}"
        );
    }
}

#[test]
fn fan_rig_file_steady_state_with_coulomb_and_steel_shaft() {
    let d = params_dir();
    for method in METHODS {
        let p = with_method(
            RigParams::load(&d.join("rig_fan_real_load.ron")).unwrap(),
            method,
        );
        let mut rig = Rig::new(&p, &d).unwrap();
        let u = 0.5; // V → 0.5 A through the PA228 current loop (2 kHz) with compliance
        for _ in 0..300 {
            rig.step(&RigInput { u1: u, u2: 0.0 }, 1e-3);
        }
        let LoadSpec::Fan { b1, b2, .. } = p.load.clone().unwrap() else {
            panic!()
        };
        let m = &p.actuator;
        let b1t = b1 + m.b;
        let t = m.kt * u * p.actuator_amp.gain - m.coulomb; // tanh(ω/0.01) = 1 at ~90 rad/s
        let exact = (-b1t + (b1t * b1t + 4.0 * b2 * t).sqrt()) / (2.0 * b2);
        let s = rig.sense();
        // Tolerance: 0.1 % relative on both sides of the shaft.
        assert!(
            ((s.omega1 - exact) / exact).abs() < 1e-3,
            "ω1 = {}, expected {exact}",
            s.omega1
        );
        assert!(
            ((s.omega2 - exact) / exact).abs() < 1e-3,
            "ω2 = {}",
            s.omega2
        );
        // In steady state the shaft carries the fan torque.
        let tf = b1 * exact + b2 * exact * exact;
        assert!(
            ((s.shaft_torque - tf) / tf).abs() < 1e-3,
            "{method:?}: shaft {}",
            s.shaft_torque
        );
    }
}

fn energy_run(coupling: CouplingParams, method: IntegratorMethod) -> f64 {
    let mut p = with_method(
        rig_params(coupling, LoadSpec::Inertia { j: 2.0e-6, b: 0.0 }),
        method,
    );
    p.actuator.b = 0.0;
    let mut rig = Rig::new(&p, Path::new(".")).unwrap();
    rig.set_state(RigState {
        theta1: 1e-3,
        omega1: 10.0,
        theta2: 0.0,
        omega2: 10.0,
        ..Default::default()
    });
    eprintln!("substeps per 1 ms: {}", rig.substeps(1e-3));
    let e0 = rig.energy();
    let mut worst = 0.0f64;
    for _ in 0..10_000 {
        rig.step(&RigInput::default(), 1e-3);
        worst = worst.max(((rig.energy() - e0) / e0).abs());
    }
    worst
}

#[test]
fn undamped_steel_shaft_conserves_energy_over_10_s() {
    // The paper's 8 mm steel shaft (Ks ≈ 425 N·m/rad, torsional mode ≈ 3 kHz), 1 kHz cycle.
    let c = CouplingParams::Shaft {
        g: 79.3e9,
        d: 8e-3,
        length: 0.075,
        damping: 0.0,
    };
    // Tolerance: 0.1 % of the initial energy over 10 s (RK4 at h·ω = 0.04: ~3e-4 expected).
    let worst = energy_run(c.clone(), IntegratorMethod::Rk4);
    eprintln!("RK4: steel shaft energy drift over 10 s: {worst:e}");
    assert!(worst < 1e-3, "RK4: energy drift {worst}");
    // The exponential method discretises this linear system exactly: rounding only
    // (tolerance 1e-8 over 10 000 cycles; observed ~6e-10).
    let worst = energy_run(c, IntegratorMethod::Exponential);
    eprintln!("exponential: steel shaft energy drift over 10 s: {worst:e}");
    assert!(worst < 1e-8, "exponential: energy drift {worst}");
}

#[test]
fn undamped_soft_spring_conserves_energy_over_10_s() {
    let c = CouplingParams::Flexible {
        ks: 5.0,
        damping: 0.0,
    };
    // Tolerance: 0.1 % of the initial energy over 10 s (RK4); rounding only, 1e-8
    // (exponential).
    let worst = energy_run(c.clone(), IntegratorMethod::Rk4);
    assert!(worst < 1e-3, "RK4: energy drift {worst}");
    let worst = energy_run(c, IntegratorMethod::Exponential);
    assert!(worst < 1e-8, "exponential: energy drift {worst}");
}

#[test]
fn stiff_shaft_at_1khz_is_stable_and_matches_rigid_solution() {
    let d = params_dir();
    for method in METHODS {
        let flex = with_method(
            RigParams::load(&d.join("rig_real_load.ron")).unwrap(),
            method,
        );
        let rigid = RigParams {
            coupling: CouplingParams::Rigid,
            ..flex.clone()
        };
        let mut a = Rig::new(&flex, &d).unwrap();
        let mut b = Rig::new(&rigid, &d).unwrap();
        let mut sig = SignalSpec::Sine {
            amplitude: 0.2,
            freq_hz: 2.0,
            phase_deg: 0.0,
            offset: 0.0,
        }
        .build(&d)
        .unwrap();
        let (mut max_w, mut max_err, mut max_twist) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            let u = sig.value(t);
            a.step(&RigInput { u1: u, u2: 0.0 }, 1e-3);
            b.step(&RigInput { u1: u, u2: 0.0 }, 1e-3);
            let (sa, sb) = (a.sense(), b.sense());
            assert!(
                sa.omega1.is_finite() && sa.theta2.is_finite(),
                "unstable at cycle {k}"
            );
            max_w = max_w.max(sb.omega1.abs());
            max_err = max_err
                .max((sa.omega1 - sb.omega1).abs())
                .max((sa.omega2 - sb.omega1).abs());
            max_twist = max_twist.max((sa.theta1 - sa.theta2).abs());
        }
        // Tolerance: 0.5 % of the speed range at 2 Hz (low frequency), Coulomb friction included.
        assert!(
            max_err < 5e-3 * max_w,
            "{method:?}: max |Δω| = {max_err}, range {max_w}"
        );
        // Stable: the twist stays at the level of the transmitted torque / Ks (< 1 mrad).
        assert!(max_twist < 1e-3, "{method:?}: twist {max_twist}");
    }
}

#[test]
fn rig_is_deterministic_bit_for_bit() {
    let d = params_dir();
    for method in METHODS {
        let mut p = with_method(
            RigParams::load(&d.join("rig_emulated_load.ron")).unwrap(),
            method,
        );
        p.noise.current_std = 0.01;
        let run = || {
            let mut rig = Rig::new(&p, &d).unwrap();
            let mut sig = SignalSpec::Prbs {
                seed: 7,
                amplitude: 0.3,
                bit_time: 5e-3,
                order: 9,
                offset: 0.0,
            }
            .build(&d)
            .unwrap();
            let mut out = Vec::new();
            for k in 0..200 {
                let s = rig.sense();
                out.push((
                    s.omega1.to_bits(),
                    s.i1.to_bits(),
                    s.count2,
                    s.edge_time1.to_bits(),
                ));
                let u = sig.value(k as f64 * 1e-3);
                rig.step(
                    &RigInput {
                        u1: u,
                        u2: -0.5 * u,
                    },
                    1e-3,
                );
            }
            out
        };
        assert_eq!(run(), run(), "{method:?}");
    }
}

#[test]
fn compliance_limits_current_slew() {
    // A 5 A step command: the current cannot rise faster than (V − R i − Ke ω)/L.
    for method in METHODS {
        let p = with_method(
            rig_params(CouplingParams::Rigid, LoadSpec::Inertia { j: 2e-6, b: 0.0 }),
            method,
        );
        let mut rig = Rig::new(&p, Path::new(".")).unwrap();
        rig.step(&RigInput { u1: 5.0, u2: 0.0 }, 1e-5);
        let i = rig.sense().i1;
        let max_rate = p.actuator_amp.supply_v / p.actuator.l; // A/s at i = 0, ω = 0
        assert!(
            i <= max_rate * 1e-5 * 1.0001 && i > 0.0,
            "i = {i}, bound {}",
            max_rate * 1e-5
        );
        // Without compliance the 2 kHz loop would give 5·(1 − e^{−2π·2000·1e-5}) ≈ 0.59 A.
        assert!(i < 0.5, "{method:?}: i = {i}");
    }
}

#[test]
fn sensor_counts_follow_floor_of_angle() {
    let d = params_dir();
    for method in METHODS {
        let p = with_method(
            RigParams::load(&d.join("rig_real_load.ron")).unwrap(),
            method,
        );
        let mut rig = Rig::new(&p, &d).unwrap();
        let q = rig.encoder().q();
        for k in 0..300 {
            let u = if k < 150 { 1.0 } else { -1.0 };
            rig.step(&RigInput { u1: u, u2: 0.0 }, 1e-3);
            let s = rig.sense();
            assert_eq!(s.count1, (s.theta1 / q).floor() as i64);
            assert_eq!(s.count2, (s.theta2 / q).floor() as i64);
            if s.count1 != 0 {
                assert!(s.edge_time1 > 0.0 && s.edge_time1 <= s.t);
            }
        }
    }
}

/// Voltage drive against a locked rotor (1 kg·m² load, negligible back-EMF): the current
/// rises as (U/R)(1 − e^{−t R/L}) until it reaches the amplifier's limit at
/// t* = −(L/R) ln(1 − R i_lim/U) and is held there; after the input reverses it falls as
/// −U/R + (i_lim + U/R) e^{−(t−t1) R/L} to −i_lim and is held again.
#[test]
fn voltage_drive_current_limit_matches_closed_form() {
    let m = MotorParams {
        ke: 1e-9,
        coulomb: 0.0,
        b: 0.0,
        ..MotorParams::pittman_9232()
    };
    let amp = AmplifierParams {
        mode: AmplifierMode::Voltage,
        gain: 1.0,
        bandwidth_hz: 2000.0,
        supply_v: 24.0,
        i_limit: 0.5,
    };
    let (r, l, lim, u, t1) = (m.r, m.l, 0.5, 4.0, 2e-3);
    let tau = l / r;
    let exact = |t: f64| -> f64 {
        if t < t1 {
            (u / r * (1.0 - (-t / tau).exp())).min(lim)
        } else {
            (-u / r + (lim + u / r) * (-(t - t1) / tau).exp()).max(-lim)
        }
    };
    let t_star = -tau * (1.0 - r * lim / u).ln();
    assert!(
        t_star > 1e-4 && t_star < t1,
        "the limit is reached inside phase 1"
    );
    // Tolerance 1e-9 A for both: the exponential method locates the limit to within
    // dt/2^20 and puts the current on it; RK4 (100 substeps of 0.5 µs) overshoots it inside
    // the cycle, but `Rig::step` clamps the current to the limit at the end of each cycle.
    // The limit is reached inside the cycle [400, 450) µs and left at a cycle start.
    for (method, substeps) in [
        (IntegratorMethod::Exponential, None),
        (IntegratorMethod::Rk4, Some(100)),
    ] {
        let mut p = RigParams {
            actuator: m.clone(),
            actuator_amp: amp.clone(),
            ..rig_params(CouplingParams::Rigid, LoadSpec::Inertia { j: 1.0, b: 0.0 })
        };
        p.integrator.method = method;
        p.integrator.substeps = substeps;
        let mut rig = Rig::new(&p, Path::new(".")).unwrap();
        let dt = 5e-5;
        let mut worst = 0.0f64;
        for k in 1..=100 {
            let t0 = (k - 1) as f64 * dt;
            let v = if t0 < t1 { u } else { -u };
            rig.step(&RigInput { u1: v, u2: 0.0 }, dt);
            let s = rig.sense();
            worst = worst.max((s.i1 - exact(k as f64 * dt)).abs());
        }
        assert!(worst < 1e-9, "{method:?}: worst current error {worst} A");
        eprintln!("{method:?}: voltage drive with current limit, worst error {worst:.2e} A");
    }
}
