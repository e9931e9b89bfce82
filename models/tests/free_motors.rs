//! The rig with the shaft off (`shaft: Removed`, `Disc`): two free motors, each checked
//! against the closed form of a motor under a constant current, with both integration
//! methods.

use hil_models::rig::{Rig, RigInput, RigParams, RigState, Shaft, Side};
use hil_models::{IntegratorMethod, MotorParams};
use std::path::{Path, PathBuf};

fn params_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../params")
}

/// ω(t) and θ(t) of `J ω' = Kt i − B ω − T_c` (ω > 0 throughout, where the regularised
/// Coulomb term is T_c to machine precision) from ω(0) = ω0, θ(0) = 0, with J the motor's
/// inertia plus `extra` (kg·m²).
fn closed_form(m: &MotorParams, extra: f64, i: f64, omega0: f64, t: f64) -> (f64, f64) {
    let j = m.j + extra;
    let sign = omega0.signum();
    let inf = (m.kt * i - sign * m.coulomb) / m.b;
    let tau = j / m.b;
    let e = (-t / tau).exp();
    (
        inf + (omega0 - inf) * e,
        inf * t + (omega0 - inf) * tau * (1.0 - e),
    )
}

/// Runs `rig` for 3 s at 1 kHz from ω1 = 10, ω2 = −20 rad/s with the currents held at
/// 0.12 A and −0.13 A (the amplifiers' commands equal to their states, so the current loop
/// is at rest); returns the largest speed and angle errors of each motor against the closed
/// form, relative to the final speed (rad/s) and to the angle turned (rad).
fn run(p: &RigParams) -> [f64; 4] {
    let (i1, i2) = (0.12, -0.13);
    let (w1, w2) = (10.0, -20.0);
    let mut rig = Rig::new(p, &params_dir()).unwrap();
    rig.set_state(RigState {
        theta1: 0.0,
        omega1: w1,
        theta2: 0.0,
        omega2: w2,
        i1,
        i2,
    });
    let gain2 = p.load_motor_amp.as_ref().unwrap().gain;
    let input = RigInput {
        u1: i1 / p.actuator_amp.gain,
        u2: i2 / gain2,
    };
    let (d1, d2) = (
        p.shaft.disc_on(Side::Actuator),
        p.shaft.disc_on(Side::LoadMotor),
    );
    let m2 = p.load_motor.as_ref().unwrap();
    let dt = 1e-3;
    let mut worst = [0.0f64; 4];
    let (end1, turned1) = closed_form(&p.actuator, d1, i1, w1, 3.0);
    let (end2, turned2) = closed_form(m2, d2, i2, w2, 3.0);
    for k in 1..=3000 {
        rig.step(&input, dt);
        let t = k as f64 * dt;
        let s = rig.state();
        let (o1, a1) = closed_form(&p.actuator, d1, i1, w1, t);
        let (o2, a2) = closed_form(m2, d2, i2, w2, t);
        worst[0] = worst[0].max((s.omega1 - o1).abs() / end1.abs());
        worst[1] = worst[1].max((s.theta1 - a1).abs() / turned1.abs());
        worst[2] = worst[2].max((s.omega2 - o2).abs() / end2.abs());
        worst[3] = worst[3].max((s.theta2 - a2).abs() / turned2.abs());
    }
    worst
}

fn rig(shaft: Shaft, method: IntegratorMethod) -> RigParams {
    let mut p = RigParams::load(&params_dir().join("rig_emulated_load.ron")).unwrap();
    p.shaft = shaft;
    p.integrator.method = method;
    p
}

/// With the shaft removed each motor follows `ω∞ + (ω0 − ω∞) e^{−Bt/J}`,
/// `ω∞ = (Kt i − T_c)/B` (≈ 120 rad/s and ≈ −190 rad/s here, time constants 1.4 s), on its
/// own: to 1e-10 of the final speed and of the angle turned over 3 s (measured: ≤ 1.5e-12
/// with the exponential method, exact on the linear part up to rounding; ≤ 5e-14 with RK4).
#[test]
fn free_motors_follow_the_closed_form() {
    for method in [IntegratorMethod::Exponential, IntegratorMethod::Rk4] {
        for shaft in [
            Shaft::Removed,
            Shaft::Disc {
                on: Side::Actuator,
                j: 4.5e-6,
            },
            Shaft::Disc {
                on: Side::LoadMotor,
                j: 4.5e-6,
            },
        ] {
            let e = run(&rig(shaft, method));
            eprintln!("{method:?} {shaft:?}: {e:?}");
            assert!(e.iter().all(|x| *x < 1e-10), "{method:?} {shaft:?}: {e:?}");
        }
    }
}

/// The coupled rig does not follow the free-motor closed form (the check above can fail):
/// the shaft makes the two motors one inertia.
#[test]
fn the_coupled_rig_is_not_two_free_motors() {
    let e = run(&rig(Shaft::Coupled, IntegratorMethod::Exponential));
    assert!(e[0] > 0.1 && e[2] > 0.1, "{e:?}");
}

/// `shaft:` in a rig file: absent means `Coupled` (and is not written back), `Removed` and
/// `Disc(..)` parse, a disc on a load motor the rig does not have names the field.
#[test]
fn shaft_field_of_a_rig_file() {
    let dir = params_dir();
    let file = dir.join("x.ron");
    let base = std::fs::read_to_string(dir.join("rig_emulated_load.ron")).unwrap();
    let p = RigParams::parse(&base, &file).unwrap();
    assert_eq!(p.shaft, Shaft::Coupled);
    let text = ron::to_string(&p).unwrap();
    assert!(!text.contains("shaft:"), "{text}");
    let with = |field: &str, src: &str| {
        src.replacen("RigParams(", &format!("RigParams(\n    {field},"), 1)
    };
    let p = RigParams::parse(&with("shaft: Removed", &base), &file).unwrap();
    assert_eq!(p.shaft, Shaft::Removed);
    let p = RigParams::parse(&with("shaft: Disc(on: Actuator, j: 4.5e-6)", &base), &file).unwrap();
    assert_eq!(p.shaft.disc_on(Side::Actuator), 4.5e-6);
    let real = std::fs::read_to_string(dir.join("rig_real_load.ron")).unwrap();
    let e = RigParams::parse(&with("shaft: Disc(on: LoadMotor, j: 4.5e-6)", &real), &file)
        .unwrap_err()
        .to_string();
    assert!(e.contains("shaft.on") && e.contains("x.ron"), "{e}");
    let e = RigParams::parse(&with("shaft: Disc(on: Actuator, j: 0.0)", &base), &file)
        .unwrap_err()
        .to_string();
    assert!(e.contains("shaft.j"), "{e}");
}
