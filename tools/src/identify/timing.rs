//! When a current sample acted: the alignment of the current column with the angle.
//!
//! A digital rig holds each command over one period (zero-order hold). Let `u_k` be the
//! torque held over `[t_k, t_{k+1})`. The angle's second difference at `t_k` is then exactly
//! `T²·(u_{k−1} + u_k)/(2J)` for a rigid inertia, so the current that goes with the
//! acceleration of [`super::smoother`] at `t_k` is the mean of two held values, and which two
//! depends on what the column holds:
//!
//! | timing | the column's sample `k` is | `u_k` | current aligned with α_k |
//! |---|---|---|---|
//! | `measured` | the current measured at `t_k`, i.e. the one that flowed over `(t_{k−1}, t_k]` (the sim rig's and a sampled current monitor's `i1`) | `i_{k+1}` | `(i_k + i_{k+1})/2` |
//! | `command` | the command applied from `t_k` on (`rig.applied.u1` × gain, a stimulus column) | `i_k` | `(i_{k−1} + i_k)/2` |
//! | `instant` | the current at `t_k` of a smooth, unheld signal | — | `i_k` |
//!
//! In the frequency domain the same shift is `z^s` on the current with `s` = 1, 0 and ½.

use serde::Serialize;

/// What a sample of the current column stands for (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum, Default)]
#[serde(rename_all = "lowercase")]
pub enum CurrentTiming {
    /// Measured at the sample time: it flowed over the period before it.
    #[default]
    Measured,
    /// Commanded at the sample time: it flows over the period after it.
    Command,
    /// The instantaneous value of a smooth signal.
    Instant,
}

impl CurrentTiming {
    /// The current aligned with the second difference of the angle at each sample (the
    /// end samples copy their neighbour).
    pub fn align(self, i: &[f64]) -> Vec<f64> {
        let n = i.len();
        match self {
            CurrentTiming::Instant => i.to_vec(),
            CurrentTiming::Measured => (0..n)
                .map(|k| 0.5 * (i[k] + i[(k + 1).min(n - 1)]))
                .collect(),
            CurrentTiming::Command => (0..n)
                .map(|k| 0.5 * (i[k.saturating_sub(1)] + i[k]))
                .collect(),
        }
    }

    /// Samples by which the held torque `u` leads the column: `U(z) = z^s·I(z)`.
    pub fn shift(self) -> f64 {
        match self {
            CurrentTiming::Measured => 1.0,
            CurrentTiming::Command => 0.0,
            CurrentTiming::Instant => 0.5,
        }
    }

    /// Lower-case name, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            CurrentTiming::Measured => "measured",
            CurrentTiming::Command => "command",
            CurrentTiming::Instant => "instant",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::smoother::differences;

    /// A rigid inertia under a ZOH torque: the second difference of the exact angle equals
    /// the aligned current · Kt/J for both conventions (to rounding).
    #[test]
    fn alignment_is_exact_for_a_held_torque() {
        let (j, kt, dt) = (2e-5, 0.04, 1e-3);
        let n = 200;
        let u: Vec<f64> = (0..n).map(|k| ((k as f64) * 0.37).sin()).collect();
        let (mut th, mut w) = (vec![0.0; n], 0.0);
        for k in 0..n - 1 {
            let a = kt * u[k] / j;
            th[k + 1] = th[k] + w * dt + 0.5 * a * dt * dt;
            w += a * dt;
        }
        let (_, alpha) = differences(&th, dt);
        let measured: Vec<f64> = (0..n)
            .map(|k| if k == 0 { 0.0 } else { u[k - 1] })
            .collect();
        let am = CurrentTiming::Measured.align(&measured);
        let ac = CurrentTiming::Command.align(&u);
        for k in 1..n - 2 {
            let expect = alpha[k] * j / kt;
            assert!((am[k] - expect).abs() < 1e-9, "{k}: {} vs {expect}", am[k]);
            assert!((ac[k] - expect).abs() < 1e-9, "{k}: {} vs {expect}", ac[k]);
        }
    }
}
