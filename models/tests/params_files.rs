//! Parameter files: the shipped files load; bad files fail with file:line:column naming the field.

use hil_models::params::{locate, parse_validated};
use hil_models::*;
use std::path::{Path, PathBuf};

fn params_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../params")
}

#[test]
fn shipped_parameter_files_load() {
    let d = params_dir();
    let m: MotorParams = load_validated(&d.join("pittman_9232.ron")).unwrap();
    assert_eq!(m, MotorParams::pittman_9232());
    let _: MotorParams = load_validated(&d.join("pittman_9232_load.ron")).unwrap();
    let a: AmplifierParams = load_validated(&d.join("pa228.ron")).unwrap();
    assert_eq!(a, AmplifierParams::pa228());
    let _: AmplifierParams = load_validated(&d.join("pa228_voltage.ron")).unwrap();
    let e: EncoderParams = load_validated(&d.join("encoder_500cpr.ron")).unwrap();
    assert_eq!(Encoder::new(&e).counts_per_rev(), 2000);
    let r: CouplingParams = load_validated(&d.join("shaft_rigid.ron")).unwrap();
    assert_eq!(r, CouplingParams::Rigid);
    let s: CouplingParams = load_validated(&d.join("shaft_steel_8mm.ron")).unwrap();
    let ks = s.stiffness().unwrap();
    // eq. 3: G·π d⁴/32 / L = 79.3e9·π·(8e-3)⁴/32/0.075 = 425.2 N·m/rad (exact to 1e-12 rel.)
    let expect = 79.3e9 * std::f64::consts::PI * 8e-3f64.powi(4) / 32.0 / 0.075;
    assert!((ks - expect).abs() < 1e-12 * expect && (ks - 425.2).abs() < 0.1);
    let _: CouplingParams = load_validated(&d.join("shaft_flexible_spring.ron")).unwrap();
    let loads = d.join("../loads");
    let p = load_spec_file(&loads.join("parker_rotor.ron")).unwrap();
    assert_eq!(p.inertia(), 2.0e-6);
    let f = load_spec_file(&loads.join("fan.ron")).unwrap();
    assert!(matches!(f, LoadSpec::Fan { .. }));
}

#[test]
fn shipped_rig_files_load_and_build() {
    let d = params_dir();
    let real = RigParams::load(&d.join("rig_real_load.ron")).unwrap();
    assert!(real.load_motor.is_none() && real.load.is_some());
    assert_eq!(real.actuator, MotorParams::pittman_9232());
    let emu = RigParams::load(&d.join("rig_emulated_load.ron")).unwrap();
    assert!(emu.load_motor.is_some() && emu.load_motor_amp.is_some() && emu.load.is_none());
    let fan = RigParams::load(&d.join("rig_fan_real_load.ron")).unwrap();
    assert!(matches!(fan.load, Some(LoadSpec::Fan { .. })));
    for p in [&real, &emu, &fan] {
        let mut rig = Rig::new(p, &d).unwrap();
        rig.step(&RigInput { u1: 0.5, u2: 0.0 }, 1e-3);
        assert!(rig.sense().omega1 > 0.0);
    }
}

fn err_of<T: serde::de::DeserializeOwned + Validate + std::fmt::Debug>(src: &str) -> ParamError {
    parse_validated::<T>(src, Path::new("params/bad.ron")).unwrap_err()
}

const MOTOR: &str = "MotorParams(
    r: 3.97,
    l: 2.6e-3,
    kt: 0.0373,
    ke: 0.0373,
    j: 3.2e-6,
    b: 2.3e-6,
    coulomb: 4.2e-3,
    i_max: 5.9,
    u_max: 24.0,
)";

#[test]
fn negative_inertia_names_file_line_column_and_field() {
    let src = MOTOR.replace("j: 3.2e-6", "j: -1e-6");
    let e = err_of::<MotorParams>(&src);
    assert_eq!((e.line, e.column), (6, 5), "{e}");
    assert_eq!(
        e.to_string(),
        "params/bad.ron:6:5: field `j` must be a positive inertia in kg·m², got -1e-6"
    );
}

#[test]
fn zero_resistance_and_nan_fail() {
    let e = err_of::<MotorParams>(&MOTOR.replace("r: 3.97", "r: 0.0"));
    assert_eq!((e.line, e.column), (2, 5), "{e}");
    assert!(
        e.message.contains("`r`") && e.message.contains("positive resistance"),
        "{e}"
    );
    let e = err_of::<MotorParams>(&MOTOR.replace("b: 2.3e-6", "b: NaN"));
    assert_eq!((e.line, e.column), (7, 5), "{e}");
    assert!(
        e.message.contains("`b`") && e.message.contains("NaN"),
        "{e}"
    );
    let e = err_of::<MotorParams>(&MOTOR.replace("kt: 0.0373", "kt: inf"));
    assert!(e.message.contains("`kt`"), "{e}");
}

#[test]
fn unknown_key_and_missing_field_fail_with_position() {
    let e = err_of::<MotorParams>(&MOTOR.replace("    b: 2.3e-6,", "    bb: 2.3e-6,"));
    assert_eq!(e.line, 7, "{e}");
    assert!(
        e.message.contains("unknown field `bb`") && e.message.contains("`b`"),
        "{e}"
    );
    let e = err_of::<MotorParams>(&MOTOR.replace("    kt: 0.0373,\n", ""));
    assert!(e.message.contains("missing field `kt`"), "{e}");
    assert!(e.line >= 1 && e.column >= 1);
    let e = err_of::<CouplingParams>("Flexible(ks: 1.0, damping: 0.0, stiff: 2.0)");
    assert!(e.message.contains("unknown field `stiff`"), "{e}");
    assert_eq!((e.line, e.column), (1, 33), "{e}");
}

#[test]
fn missing_file_is_an_error_at_1_1() {
    let e = load_validated::<MotorParams>(Path::new("/nonexistent/m.ron")).unwrap_err();
    assert_eq!((e.line, e.column), (1, 1));
    assert!(e.to_string().starts_with("/nonexistent/m.ron:1:1: "), "{e}");
}

#[test]
fn rig_file_inline_errors_are_positioned_in_the_rig_file() {
    let d = params_dir();
    let src = r#"RigParams(
    actuator: "pittman_9232.ron",
    actuator_amp: "pa228.ron",
    coupling: Shaft(g: 79.3e9, d: 8e-3, length: 0.075, damping: 0.0),
    load: Inertia(
        j: -2e-6,
        b: 1e-6,
    ),
    encoder: (cpr: 500),
)"#;
    let path = d.join("inline_test.ron");
    let e = RigParams::parse(src, &path).unwrap_err();
    assert_eq!((e.line, e.column), (6, 9), "{e}");
    assert!(
        e.message
            .contains("field `load.j` must be a positive inertia"),
        "{e}"
    );
    // unknown key inside an inline part: position of the key in the rig file
    let bad = src.replace("j: -2e-6", "jj: 2e-6");
    let e = RigParams::parse(&bad, &path).unwrap_err();
    assert_eq!(e.line, 6, "{e}");
    assert!(e.message.contains("unknown field `jj`"), "{e}");
    // a missing referenced file names the rig file and the field
    let bad = src.replace("pa228.ron", "nope.ron");
    let e = RigParams::parse(&bad, &path).unwrap_err();
    assert_eq!((e.line, e.column), (3, 19), "{e}");
    assert!(e.message.contains("`actuator_amp`"), "{e}");
    // good inline version parses
    let ok = src.replace("j: -2e-6", "j: 2e-6");
    let p = RigParams::parse(&ok, &path).unwrap();
    assert_eq!(p.far_inertia(), 2e-6);
}

#[test]
fn locate_finds_nested_fields() {
    let src = "(\n  nodes: {\n    \"rig\": (kind: Rig),\n  },\n  actuator: (r: 1, j: 2),\n  load: Sum([Inertia(j: 1, b: 2)]),\n)";
    assert_eq!(locate(src, "actuator.j"), (5, 20));
    assert_eq!(locate(src, "actuator"), (5, 3));
    assert_eq!(locate(src, "load.j"), (6, 22));
    assert_eq!(locate(src, "nodes"), (2, 3));
    assert_eq!(locate(src, "missing"), (1, 1));
}

#[test]
fn load_and_signal_specs_validate() {
    let e = err_of::<LoadSpec>("Fan(j: 1e-6, b1: 0.0, b2: -1.0)");
    assert!(e.message.contains("field `b2`"), "{e}");
    let e = err_of::<LoadSpec>("Sum([Inertia(j: 1e-6, b: 0.0), Inertia(j: 0.0, b: 0.0)])");
    assert!(e.message.contains("field `[1].j`"), "{e}");
    let e =
        err_of::<SignalSpec>("Chirp(f0: 0.0, f1: 100.0, duration: 1.0, amplitude: 1.0, log: true)");
    assert!(e.message.contains("field `f0`"), "{e}");
    let ok: SignalSpec = parse_validated(
        "Sum([Sine(amplitude: 1.0, freq_hz: 2.0), Prbs(seed: 3, amplitude: 0.5, bit_time: 0.01)])",
        Path::new("x.ron"),
    )
    .unwrap();
    assert!(matches!(ok, SignalSpec::Sum(_)));
}

#[test]
fn integrator_method_selection_in_rig_files() {
    let d = params_dir();
    let path = d.join("integrator_test.ron");
    let base = r#"RigParams(
    actuator: "pittman_9232.ron",
    actuator_amp: "pa228.ron",
    coupling: "shaft_steel_8mm.ron",
    load: "../loads/parker_rotor.ron",
    encoder: "encoder_500cpr.ron",
    INTEGRATOR
)"#;
    let with = |s: &str| base.replace("INTEGRATOR", s);
    // Default: the exponential method; RK4 settings keep their defaults.
    let p = RigParams::parse(&with(""), &path).unwrap();
    assert_eq!(p.integrator, IntegratorParams::default());
    assert_eq!(p.integrator.method, IntegratorMethod::Exponential);
    // `integrator: (method: Rk4)` selects RK4; its existing settings still apply.
    let p = RigParams::parse(&with("integrator: (method: Rk4),"), &path).unwrap();
    assert_eq!(p.integrator.method, IntegratorMethod::Rk4);
    let p = RigParams::parse(
        &with("integrator: (method: Rk4, substeps: Some(40), h_omega: 0.02),"),
        &path,
    )
    .unwrap();
    let rig = Rig::new(&p, &d).unwrap();
    assert_eq!(
        (rig.method(), rig.substeps(1e-3)),
        (IntegratorMethod::Rk4, 40)
    );
    assert_eq!(p.integrator.h_omega, 0.02);
    let p = RigParams::parse(&with("integrator: (tolerance: 1e-9),"), &path).unwrap();
    assert_eq!(p.integrator.tolerance, 1e-9);
    // `substeps` without `method: Rk4` is an error at the field, saying what to do.
    let e = RigParams::parse(&with("integrator: (substeps: Some(40)),"), &path).unwrap_err();
    assert_eq!((e.line, e.column), (7, 18), "{e}");
    assert!(
        e.message.contains("`integrator.substeps`") && e.message.contains("method: Rk4"),
        "{e}"
    );
    let e = RigParams::parse(&with("integrator: (tolerance: 0.5),"), &path).unwrap_err();
    assert!(e.message.contains("`integrator.tolerance`"), "{e}");
    let e = RigParams::parse(&with("integrator: (method: Euler),"), &path).unwrap_err();
    assert!(
        e.message.contains("Euler") && e.message.contains("Exponential"),
        "{e}"
    );
}
