//! The stability guard `hil check` runs: a law simulated on the linearised rig.

use super::{EmulationInput, Emulator, EmulatorRig, LawSpec};
use crate::load::LoadSpec;

/// Outcome of [`stability`].
#[derive(Debug, Clone, PartialEq)]
pub struct Stability {
    /// k = (J_L − J₂)/(J₁ + J₂).
    pub k: f64,
    /// Whether the simulated closed loop stayed bounded.
    pub stable: bool,
    /// Peak |ω| of the linearised loop after a 10 mN·m torque pulse, rad/s.
    pub peak_speed: f64,
}

/// Checks a law on the linearised rig (rigid shaft, no Coulomb friction, no quantisation):
/// a 10 ms, 10 mN·m actuator torque pulse, then 2 s of free motion. Unstable when the speed
/// grows beyond 100× the bound of a passive load, or the oscillation in the last 0.2 s is
/// not decaying. Deterministic and takes a few milliseconds.
///
/// The laws meant for a rig known to ±10 % ([`LawSpec::AdaptiveModelFollowing`],
/// inverse dynamics with the stick–slip friction observer) are checked on the rig file's
/// values and also with the true shaft inertia and load-motor torque constant at ×0.9 and
/// ×1.1 of them (four corners); the worst of the five runs is returned.
pub fn stability(law: &LawSpec, load: &LoadSpec, rig: &EmulatorRig) -> Result<Stability, String> {
    let corners: &[(f64, f64)] = if law.is_for_uncertain_rig() {
        &[(1.0, 1.0), (0.9, 0.9), (0.9, 1.1), (1.1, 0.9), (1.1, 1.1)]
    } else {
        &[(1.0, 1.0)]
    };
    let mut worst: Option<Stability> = None;
    for &(js, ks) in corners {
        let s = simulate(law, load, rig, js, ks)?;
        let worse = match &worst {
            None => true,
            Some(w) => {
                (w.stable && !s.stable) || (w.stable == s.stable && s.peak_speed > w.peak_speed)
            }
        };
        if worse {
            worst = Some(s);
        }
    }
    Ok(worst.expect("at least the nominal run"))
}

/// One run of [`stability`]'s check with the true inertia ×`j_scale` and the true load-motor
/// torque constant ×`kt_scale` of the rig file's.
fn simulate(
    law: &LawSpec,
    load: &LoadSpec,
    rig: &EmulatorRig,
    j_scale: f64,
    kt_scale: f64,
) -> Result<Stability, String> {
    let mut lin = rig.clone();
    lin.actuator.coulomb = 0.0;
    lin.motor.coulomb = 0.0;
    lin.i_limit = f64::INFINITY;
    lin.q = 1e-12; // effectively unquantised
    let built = load
        .build(std::path::Path::new("."))
        .map_err(|e| e.to_string())?;
    let jl = built.inertia();
    let (j1, j2) = (rig.actuator.j, rig.motor.j);
    let k = (jl - j2) / (j1 + j2);
    let mut emu = Emulator::new(law, built, lin.clone());
    let dt = rig.dt;
    let j = (j1 + j2) * j_scale;
    let b = rig.actuator.b + rig.motor.b;
    let pulse = 0.01;
    let bound = 100.0 * pulse * 0.01 / j1; // 100× the speed the pulse gives the actuator alone
    let n = (2.0 / dt).ceil() as usize;
    let (mut th, mut w) = (0.0f64, 0.0f64);
    let mut peak = 0.0f64;
    let mut tail = Vec::new();
    for kk in 0..n {
        let t = kk as f64 * dt;
        let tq1 = if t < 0.01 { pulse } else { 0.0 };
        let i1 = tq1 / rig.actuator.kt;
        let out = emu.step(&EmulationInput {
            t,
            count1: (th / lin.q).floor() as i64,
            count2: (th / lin.q).floor() as i64,
            i1,
            edge_time2: t,
        });
        // Exact ZOH for J ω' = T − B ω over the cycle.
        let torque = tq1 + rig.motor.kt * kt_scale * out.i;
        let (wn, dth) = if b > 0.0 {
            let e = (-b / j * dt).exp();
            let wi = torque / b;
            (wi + (w - wi) * e, wi * dt + (w - wi) * (1.0 - e) * j / b)
        } else {
            (w + torque / j * dt, w * dt + 0.5 * torque / j * dt * dt)
        };
        th += dth;
        w = wn;
        if !w.is_finite() || w.abs() > bound {
            return Ok(Stability {
                k,
                stable: false,
                peak_speed: w.abs(),
            });
        }
        peak = peak.max(w.abs());
        if kk + 400 >= n {
            tail.push(w);
        }
    }
    // Oscillation (deviation from the mean) in the last 0.4 s: the second half must not
    // exceed the first.
    let half = tail.len() / 2;
    let dev = |s: &[f64]| {
        let mean = s.iter().sum::<f64>() / s.len() as f64;
        s.iter().map(|x| (x - mean).abs()).fold(0.0, f64::max)
    };
    let (d1, d2) = (dev(&tail[..half]), dev(&tail[half..]));
    let stable = d2 <= d1 * 1.01 + 1e-9 * peak.max(1.0);
    Ok(Stability {
        k,
        stable,
        peak_speed: peak,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::EstimatorSpec;

    fn rig() -> EmulatorRig {
        EmulatorRig::pittman_pair()
    }

    fn raw_id() -> LawSpec {
        LawSpec::inverse_dynamics(EstimatorSpec::FilteredDifference { cutoff_hz: 0.0 })
    }

    /// Raw differencing: stable for −1 < k < 2 (k = (J_L − J₂)/(J₁ + J₂)), unstable beyond.
    #[test]
    fn raw_inverse_dynamics_stable_for_k_between_minus_1_and_2() {
        let r = rig();
        let j12 = r.actuator.j + r.motor.j;
        for (k, expect) in [
            (-0.19, true),
            (0.8, true),
            (1.2, true),
            (1.9, true),
            (2.1, false),
            (3.0, false),
        ] {
            let jl = r.motor.j + k * j12;
            let load = LoadSpec::Inertia { j: jl, b: 0.0 };
            let s = stability(&raw_id(), &load, &r).unwrap();
            assert_eq!(s.stable, expect, "k = {k}: {s:?}");
        }
    }

    /// Inverse dynamics with the observer (also with the stick–slip friction observer) is
    /// stable for a light load and unstable for a heavy one (k = 9.5 at 20×); adaptive
    /// model following is stable from 0.05× to 100×, also with the true inertia and torque
    /// constant ±10 % off.
    #[test]
    fn guard_for_the_new_laws() {
        let r = rig();
        let idss: LawSpec = ron::from_str(
            "InverseDynamics(estimator: Observer(bandwidth_hz: 40.0), coulomb_sign: StickSlip)",
        )
        .unwrap();
        for (f, expect) in [(0.2, true), (1.0, true), (20.0, false)] {
            let load = LoadSpec::Inertia {
                j: f * r.motor.j,
                b: 1e-6,
            };
            let s = stability(&idss, &load, &r).unwrap();
            assert_eq!(s.stable, expect, "{f}×: {s:?}");
        }
        for bw in [10.0, 150.0] {
            let amf: LawSpec =
                ron::from_str(&format!("AdaptiveModelFollowing(bandwidth_hz: {bw})")).unwrap();
            for f in [0.05, 0.2, 1.0, 20.0, 100.0] {
                let load = LoadSpec::Inertia {
                    j: f * r.motor.j,
                    b: 1e-6,
                };
                let s = stability(&amf, &load, &r).unwrap();
                assert!(s.stable, "{bw} Hz, {f}×: {s:?}");
            }
        }
    }

    /// Model following stays stable from 0.5× to 10× the load motor's inertia.
    #[test]
    fn model_following_is_stable_over_the_sweep() {
        let r = rig();
        let law = LawSpec::model_following(40.0);
        for f in [0.5, 1.0, 2.0, 5.0, 10.0] {
            let load = LoadSpec::Inertia {
                j: f * r.motor.j,
                b: 1e-6,
            };
            let s = stability(&law, &load, &r).unwrap();
            assert!(s.stable, "{f}×: {s:?}");
        }
    }
}
