//! The motor + amplifier model of `rig::electrical` as a piecewise-affine system: in each
//! regime (linear, current-limited, compliance-limited) both di/dt and the torque-producing
//! current are affine in (i, ω), so the exponential method integrates each regime exactly
//! and only has to find the instants where the regime changes.
//!
//! | mode | regime | di/dt | torque current |
//! |---|---|---|---|
//! | transconductance, L > 0 | `Linear` | ω_c (i_cmd − i) | i |
//! | | `High` / `Low` (supply compliance) | (±V − R i − Ke ω)/L | i |
//! | transconductance, L = 0 | `Linear` | ω_c (i_cmd − i) | i |
//! | | `High` / `Low` | ω_c (i_cmd − i) | (±V − Ke ω)/R |
//! | voltage, L > 0 | `Linear` | (U − R i − Ke ω)/L | i |
//! | | `High` / `Low` (current limit reached) | 0 | ±i_lim |
//! | | `FreeHigh` / `FreeLow` (above the limit, falling) | (U − R i − Ke ω)/L | ±i_lim |
//! | voltage, L = 0 | `Linear` | 0 | (U − Ke ω)/R |
//! | | `High` / `Low` | 0 | ±i_lim |
//!
//! [`classify`] mirrors the branch that `electrical` takes, so that
//! `affine(classify(..))` evaluates to exactly the same model.

use crate::amplifier::{AmplifierMode, AmplifierParams};
use crate::motor::MotorParams;

/// Regime of one motor + amplifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub(crate) enum Regime {
    /// No limit active.
    #[default]
    Linear,
    /// Upper limit active (compliance at +V, or current held at +i_lim).
    High,
    /// Lower limit active.
    Low,
    /// Voltage mode: current above +i_lim and falling (torque clamped, current free).
    FreeHigh,
    /// Voltage mode: current below −i_lim and rising.
    FreeLow,
}

/// di/dt = `di_i`·i + `di_w`·ω + `di_c` and torque current = `tq_i`·i + `tq_w`·ω + `tq_c`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Affine {
    pub di_i: f64,
    pub di_w: f64,
    pub di_c: f64,
    pub tq_i: f64,
    pub tq_w: f64,
    pub tq_c: f64,
}

#[cfg(test)]
impl Affine {
    /// (torque current, di/dt) at current `i` (A) and speed `omega` (rad/s).
    pub fn eval(&self, i: f64, omega: f64) -> (f64, f64) {
        (
            self.tq_i * i + self.tq_w * omega + self.tq_c,
            self.di_i * i + self.di_w * omega + self.di_c,
        )
    }
}

/// The regime `electrical` is in for input `u` (V), current `i` (A), speed `omega` (rad/s).
pub(crate) fn classify(m: &MotorParams, a: &AmplifierParams, u: f64, i: f64, omega: f64) -> Regime {
    let v = a.supply_v.min(m.u_max);
    let lim = a.i_limit.min(m.i_max);
    match a.mode {
        AmplifierMode::Transconductance => {
            if m.l > 0.0 {
                let rate = a.omega_c() * (a.current_command(u, m.i_max) - i);
                let emf = m.r * i + m.ke * omega;
                let lo = (-v - emf) / m.l;
                let hi = (v - emf) / m.l;
                if rate < lo {
                    Regime::Low
                } else if rate > hi {
                    Regime::High
                } else {
                    Regime::Linear
                }
            } else {
                let lo = (-v - m.ke * omega) / m.r;
                let hi = (v - m.ke * omega) / m.r;
                if i < lo {
                    Regime::Low
                } else if i > hi {
                    Regime::High
                } else {
                    Regime::Linear
                }
            }
        }
        AmplifierMode::Voltage => {
            let uu = a.voltage_command(u, m.u_max);
            if m.l > 0.0 {
                let di = (uu - m.r * i - m.ke * omega) / m.l;
                if i >= lim && di > 0.0 {
                    Regime::High
                } else if i <= -lim && di < 0.0 {
                    Regime::Low
                } else if i > lim {
                    Regime::FreeHigh
                } else if i < -lim {
                    Regime::FreeLow
                } else {
                    Regime::Linear
                }
            } else {
                let i_free = (uu - m.ke * omega) / m.r;
                if i_free > lim {
                    Regime::High
                } else if i_free < -lim {
                    Regime::Low
                } else {
                    Regime::Linear
                }
            }
        }
    }
}

/// The affine form of regime `r` for input `u` (V).
pub(crate) fn affine(m: &MotorParams, a: &AmplifierParams, u: f64, r: Regime) -> Affine {
    let v = a.supply_v.min(m.u_max);
    let lim = a.i_limit.min(m.i_max);
    let current = Affine {
        tq_i: 1.0,
        ..Affine::default()
    };
    match a.mode {
        AmplifierMode::Transconductance => {
            let wc = a.omega_c();
            let i_cmd = a.current_command(u, m.i_max);
            let loop_ = Affine {
                di_i: -wc,
                di_c: wc * i_cmd,
                ..current
            };
            // At the supply limit ±V: the voltage sets di/dt (L > 0) or the current (L = 0).
            let sat = |vv: f64| {
                if m.l > 0.0 {
                    Affine {
                        di_i: -m.r / m.l,
                        di_w: -m.ke / m.l,
                        di_c: vv / m.l,
                        ..current
                    }
                } else {
                    Affine {
                        tq_i: 0.0,
                        tq_w: -m.ke / m.r,
                        tq_c: vv / m.r,
                        ..loop_
                    }
                }
            };
            match r {
                Regime::High | Regime::FreeHigh => sat(v),
                Regime::Low | Regime::FreeLow => sat(-v),
                Regime::Linear => loop_,
            }
        }
        AmplifierMode::Voltage => {
            let uu = a.voltage_command(u, m.u_max);
            if m.l > 0.0 {
                let free = Affine {
                    di_i: -m.r / m.l,
                    di_w: -m.ke / m.l,
                    di_c: uu / m.l,
                    ..current
                };
                let held = |c: f64| Affine {
                    tq_i: 0.0,
                    tq_c: c,
                    ..Affine::default()
                };
                match r {
                    Regime::Linear => free,
                    Regime::High => held(lim),
                    Regime::Low => held(-lim),
                    Regime::FreeHigh => Affine {
                        tq_i: 0.0,
                        tq_c: lim,
                        ..free
                    },
                    Regime::FreeLow => Affine {
                        tq_i: 0.0,
                        tq_c: -lim,
                        ..free
                    },
                }
            } else {
                let tq = |c: f64| Affine {
                    tq_c: c,
                    ..Affine::default()
                };
                match r {
                    Regime::Linear => Affine {
                        tq_w: -m.ke / m.r,
                        tq_c: uu / m.r,
                        ..Affine::default()
                    },
                    Regime::High | Regime::FreeHigh => tq(lim),
                    Regime::Low | Regime::FreeLow => tq(-lim),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Gaussian;
    use crate::rig::electrical;

    /// The affine form of the classified regime reproduces `electrical` on random states,
    /// in every amplifier mode, with and without inductance (tolerance 1e-9 relative to the
    /// largest term, i.e. rounding only), and every regime is visited.
    #[test]
    fn affine_forms_reproduce_electrical() {
        let mut g = Gaussian::new(3);
        let amps = [
            AmplifierParams::pa228(),
            AmplifierParams {
                mode: AmplifierMode::Voltage,
                ..AmplifierParams::pa228()
            },
        ];
        let mut seen = std::collections::HashSet::new();
        for a in &amps {
            for l in [2.6e-3, 0.0] {
                let m = MotorParams {
                    l,
                    ..MotorParams::pittman_9232()
                };
                for _ in 0..20_000 {
                    let u = 4.0 * g.sample();
                    let i = 4.0 * g.sample();
                    let w = 400.0 * g.sample();
                    let r = classify(&m, a, u, i, w);
                    seen.insert((a.mode == AmplifierMode::Voltage, l > 0.0, r));
                    let (tq, di) = affine(&m, a, u, r).eval(i, w);
                    let (tq0, di0) = electrical(&m, a, u, i, w);
                    let scale_i = 10.0 + i.abs() + w.abs() * m.ke / m.r;
                    let scale_di = 1e3 * (1.0 + di0.abs());
                    assert!(
                        (tq - tq0).abs() <= 1e-9 * scale_i,
                        "{:?} l={l} {r:?}: torque current {tq} vs {tq0}",
                        a.mode
                    );
                    assert!(
                        (di - di0).abs() <= 1e-9 * scale_di,
                        "{:?} l={l} {r:?}: di/dt {di} vs {di0}",
                        a.mode
                    );
                }
            }
        }
        // Transconductance: 3 regimes × 2 inductances; voltage with L: 5; voltage, L = 0: 3.
        assert_eq!(seen.len(), 3 + 3 + 5 + 3, "regimes seen: {seen:?}");
    }
}
