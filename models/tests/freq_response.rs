//! Frequency response of the sampled voltage-drive plant against the ZOH discretisation of
//! the transfer functions computed from the same parameters, with both integration methods
//! (the exponential default and the RK4 reference).

use hil_models::tf::{fourth_order, paper_eq6, rigid};
use hil_models::*;
use std::f64::consts::PI;
use std::path::Path;

const T: f64 = 1e-3; // 1 kHz cycle

fn motor(l: f64) -> MotorParams {
    MotorParams {
        coulomb: 0.0,
        l,
        ..MotorParams::pittman_9232()
    }
}

fn plant(m: MotorParams, coupling: CouplingParams, load_j: f64, load_b: f64) -> RigParams {
    RigParams {
        actuator: m,
        actuator_amp: AmplifierParams::voltage(1.0, 24.0),
        coupling,
        load_motor: None,
        load_motor_amp: None,
        load: Some(LoadSpec::Inertia {
            j: load_j,
            b: load_b,
        }),
        encoder: EncoderParams::default(),
        noise: NoiseParams::default(),
        integrator: IntegratorParams::default(),
        shaft: Default::default(),
    }
}

/// Runs the rig with a multisine on integer-Hz bins over a 1 s period, after `settle` s,
/// and returns the measured H(e^{jωT}) = Y/U at each bin, for each integration method.
fn measure(p: &RigParams, bins: &[f64], settle: f64) -> Vec<(IntegratorMethod, Vec<Complex>)> {
    [IntegratorMethod::Exponential, IntegratorMethod::Rk4]
        .into_iter()
        .map(|m| {
            let mut p = p.clone();
            p.integrator.method = m;
            (m, measure_with(&p, bins, settle))
        })
        .collect()
}

fn measure_with(p: &RigParams, bins: &[f64], settle: f64) -> Vec<Complex> {
    let mut rig = Rig::new(p, Path::new(".")).unwrap();
    let mut sig = SignalSpec::Multisine {
        freqs_hz: bins.to_vec(),
        amplitude: 0.3,
        phases: signal::MultisinePhases::Schroeder,
        offset: 0.0,
    }
    .build(Path::new("."))
    .unwrap();
    let n_settle = (settle / T).round() as usize;
    let n = 1000; // one period of the multisine (1 Hz bins)
    let mut u = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    for k in 0..n_settle + n {
        let t = k as f64 * T;
        let s = rig.sense();
        let uk = sig.value(t);
        if k >= n_settle {
            u.push(uk);
            y.push(s.omega1);
        }
        rig.step(&RigInput { u1: uk, u2: 0.0 }, T);
    }
    bins.iter()
        .map(|f| {
            let (mut yu, mut uu) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
            for k in 0..n {
                let e = Complex::from_polar(1.0, -2.0 * PI * f * k as f64 * T);
                yu += e * y[k];
                uu += e * u[k];
            }
            yu / uu
        })
        .collect()
}

fn settle_time(g: &TransferFunction) -> f64 {
    let slowest = g
        .poles()
        .iter()
        .map(|p| -p.re)
        .fold(f64::INFINITY, f64::min);
    assert!(slowest > 0.0, "unstable model");
    (14.0 / slowest).max(0.1)
}

fn compare(
    label: &str,
    runs: &[(IntegratorMethod, Vec<Complex>)],
    h: &DiscreteTransferFunction,
    bins: &[f64],
) {
    for (m, h_sim) in runs {
        compare_one(&format!("{label} ({m:?})"), h_sim, h, bins);
    }
}

fn compare_one(label: &str, h_sim: &[Complex], h: &DiscreteTransferFunction, bins: &[f64]) {
    let (mut wm, mut wp) = (0.0f64, 0.0f64);
    for (f, hs) in bins.iter().zip(h_sim) {
        let hm = h.response(*f);
        let mag_err = (hs.norm() / hm.norm() - 1.0).abs();
        let ph_err = (hs / hm).arg().to_degrees().abs();
        wm = wm.max(mag_err);
        wp = wp.max(ph_err);
        // Tolerances: magnitude within 1 %, phase within 1°.
        assert!(
            mag_err < 0.01 && ph_err < 1.0,
            "{label}: at {f} Hz |H| sim {} vs model {} ({:.3} %), phase error {ph_err:.3}°",
            hs.norm(),
            hm.norm(),
            100.0 * mag_err
        );
    }
    eprintln!(
        "{label}: worst magnitude error {:.2e} %, worst phase error {wp:.2e}°",
        100.0 * wm
    );
}

/// Bins from 1 Hz to 0.4 × Nyquist (200 Hz at 1 kHz), dense around `f_res`.
fn bins(f_res: Option<f64>) -> Vec<f64> {
    let mut b = vec![
        1.0, 2.0, 3.0, 5.0, 8.0, 13.0, 20.0, 30.0, 50.0, 80.0, 120.0, 160.0, 200.0,
    ];
    if let Some(fr) = f_res {
        for d in [-12.0, -6.0, -3.0, -1.0, 0.0, 1.0, 3.0, 6.0, 12.0] {
            let f = (fr + d).round();
            if (1.0..=200.0).contains(&f) && !b.contains(&f) {
                b.push(f);
            }
        }
    }
    b.sort_by(|a, b| a.partial_cmp(b).unwrap());
    b
}

fn resonance_hz(g: &TransferFunction) -> f64 {
    g.poles().iter().map(|p| p.im.abs()).fold(0.0, f64::max) / (2.0 * PI)
}

const LOAD_J: f64 = 2.0e-6;
const LOAD_B: f64 = 1.0e-6;

#[test]
fn soft_shaft_with_resonance_in_band_matches_zoh_fourth_order() {
    // Soft spring: Ks = 0.5 N·m/rad puts the torsional resonance near 100 Hz, inside 1–200 Hz.
    let (ks, c) = (0.5, 1.0e-5);
    let m = motor(2.6e-3);
    let g = fourth_order(&m, ks, c, LOAD_J, LOAD_B);
    let fr = resonance_hz(&g);
    assert!(fr > 20.0 && fr < 180.0, "resonance {fr} Hz not in band");
    let b = bins(Some(fr));
    let h_sim = measure(
        &plant(
            m,
            CouplingParams::Flexible { ks, damping: c },
            LOAD_J,
            LOAD_B,
        ),
        &b,
        settle_time(&g),
    );
    let h = zoh_discretize(&g, T).unwrap();
    compare("soft shaft, L kept", &h_sim, &h, &b);
}

#[test]
fn soft_shaft_with_zero_inductance_matches_zoh_of_paper_eq6() {
    let ks = 0.5;
    let m = motor(0.0);
    let g = paper_eq6(&m, ks, LOAD_J, LOAD_B);
    assert_eq!(g.order(), 3);
    let fr = resonance_hz(&g);
    assert!(fr > 20.0 && fr < 180.0, "resonance {fr} Hz not in band");
    let b = bins(Some(fr));
    let h_sim = measure(
        &plant(
            m,
            CouplingParams::Flexible { ks, damping: 0.0 },
            LOAD_J,
            LOAD_B,
        ),
        &b,
        settle_time(&g),
    );
    let h = zoh_discretize(&g, T).unwrap();
    compare("soft shaft, L = 0, eq. 6", &h_sim, &h, &b);
}

#[test]
fn paper_steel_shaft_at_1khz_matches_zoh_fourth_order_and_eq6() {
    let c = CouplingParams::steel_8mm();
    let ks = c.stiffness().unwrap();
    let m = motor(2.6e-3);
    let g = fourth_order(&m, ks, c.damping(), LOAD_J, LOAD_B);
    assert!(
        resonance_hz(&g) > 1000.0,
        "the steel shaft resonates in the kHz range"
    );
    let b = bins(None);
    let h_sim = measure(
        &plant(m.clone(), c.clone(), LOAD_J, LOAD_B),
        &b,
        settle_time(&g),
    );
    compare(
        "steel shaft, L kept",
        &h_sim,
        &zoh_discretize(&g, T).unwrap(),
        &b,
    );
    // Against the rigid reduction: the shaft is invisible below 200 Hz (tolerance 1 %, 1°).
    let gr = rigid(&m, LOAD_J, LOAD_B);
    compare(
        "steel shaft vs rigid",
        &h_sim,
        &zoh_discretize(&gr, T).unwrap(),
        &b,
    );
    // L = 0 against eq. 6 itself (undamped shaft as in the paper).
    let m0 = motor(0.0);
    let c0 = CouplingParams::Flexible { ks, damping: 0.0 };
    let g6 = paper_eq6(&m0, ks, LOAD_J, LOAD_B);
    let h_sim0 = measure(&plant(m0, c0, LOAD_J, LOAD_B), &b, settle_time(&g6));
    compare(
        "steel shaft, L = 0, eq. 6",
        &h_sim0,
        &zoh_discretize(&g6, T).unwrap(),
        &b,
    );
}

#[test]
fn eq6_is_the_l_to_zero_limit_of_the_fourth_order_function() {
    let m = motor(0.0);
    let (ks, jl, bl) = (425.0, LOAD_J, LOAD_B);
    let g6 = paper_eq6(&m, ks, jl, bl);
    let g4 = fourth_order(&m, ks, 0.0, jl, bl);
    assert_eq!(g4.order(), 3);
    for (a, b) in g6.num.iter().zip(&g4.num).chain(g6.den.iter().zip(&g4.den)) {
        // Tolerance: coefficients equal to 1e-12 relative.
        assert!((a - b).abs() <= 1e-12 * a.abs().max(b.abs()), "{a} vs {b}");
    }
    // With L: |ω/U| departs from eq. 6 at 200 Hz by ~19 % (docs/experiment.md).
    let gl = fourth_order(&motor(2.6e-3), ks, 0.0, jl, bl);
    let ratio = gl.bode(200.0).0 / g6.bode(200.0).0;
    assert!((0.75..0.9).contains(&ratio), "ratio {ratio}");
}

#[test]
fn zoh_of_first_order_is_exact() {
    // G = K/(τ s + 1) → H(z) = K (1 − a)/(z − a), a = e^{−T/τ}.
    let (k, tau) = (2.0, 0.01);
    let g = TransferFunction::new(vec![k], vec![tau, 1.0]);
    let h = zoh_discretize(&g, T).unwrap();
    let a = (-T / tau).exp();
    for f in [1.0, 50.0, 333.0] {
        let z = Complex::from_polar(1.0, 2.0 * PI * f * T);
        let exact = Complex::new(k * (1.0 - a), 0.0) / (z - a);
        assert!((h.response(f) - exact).norm() < 1e-12 * exact.norm());
    }
    let (mag, ph) = g.bode(1.0 / (2.0 * PI * tau));
    assert!((mag - k / 2f64.sqrt()).abs() < 1e-12 && (ph + 45.0).abs() < 1e-9);
}
