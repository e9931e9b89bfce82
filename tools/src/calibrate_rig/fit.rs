//! One motor of one calibration step, fitted from the step's trace with the pieces of
//! `hil identify` (plateaus, multisine, least squares): the whole drivetrain of that motor
//! (the motor alone, or with the disc), in units of the torque constant the fit is told.
//!
//! What comes out is what current and speed determine: J/Kt, B/Kt, T_c/Kt, written as
//! J, B, T_c for the Kt given (`kt_assumed`). [`super::combine`] fixes the scale.

use crate::error::ToolError;
use crate::identify::analysis::{FitOptions, FrfMethod, analyse, widened};
use crate::identify::estimate::Value;
use crate::identify::record::{Columns, Record};
use crate::identify::smoother::edge_samples;
use crate::identify::timing::CurrentTiming;
use crate::trace::Trace;
use serde::Serialize;
use std::path::Path;

/// J, B and Coulomb friction of one motor for an assumed Kt.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotorFit {
    /// Torque constant the figures are expressed with, N·m/A.
    pub kt_assumed: f64,
    /// Inertia, kg·m².
    pub j: Value,
    /// Viscous friction, N·m·s/rad.
    pub b: Value,
    /// Coulomb friction, N·m.
    pub coulomb: Value,
    /// Samples of the trace filled in by interpolation before the fit ([`MAX_GAP`]): 0 in
    /// lockstep, the cycles a realtime run skipped or lost otherwise.
    pub filled: usize,
    /// Cycles of the trace in which the rig applied its fallback (`flags.fallback`).
    pub fallback: usize,
    /// Samples the time-domain fit left out: the gaps ([`MotorRecord::gaps`]) with the
    /// start-up of its filters on either side. 0 in lockstep.
    pub left_out: usize,
}

/// Longest run of missing samples (skipped cycles, lost rows, non-finite values) that is
/// filled in to keep the grid uniform: 1000, 1 s at 1 kHz. The samples filled are left out
/// of the fit with a margin ([`MotorRecord::gaps`]) whatever the gap's length; a longer
/// stall means the run did not go as planned, and is refused.
pub const MAX_GAP: usize = 1000;

/// Trace column: 1 in a cycle in which a driver applied its fallback.
pub const FALLBACK: &str = "flags.fallback";
/// Trace column: cycles skipped right before this row (a stall of a realtime run).
pub const SKIPPED: &str = "flags.skipped";

/// Band of the time-domain fit, Hz.
pub const BAND_HZ: f64 = 40.0;

impl MotorFit {
    /// The figures for a torque constant `kt` instead (each scales with Kt).
    pub fn rescaled(&self, kt: f64) -> MotorFit {
        let s = kt / self.kt_assumed;
        let v = |x: Value| Value::new(x.value * s, x.std * s);
        MotorFit {
            kt_assumed: kt,
            j: v(self.j),
            b: v(self.b),
            coulomb: v(self.coulomb),
            ..*self
        }
    }
}

/// One motor's samples of a step's trace, as the fit sees them.
#[derive(Debug, Clone)]
pub struct MotorRecord {
    /// Current and angle on the uniform grid.
    pub record: Record,
    /// Per sample: not a clean measurement of the motion, so left out of the fit. A sample
    /// filled in (a cycle skipped or a row lost: on the sim rig the plant did not move in
    /// it, on hardware it moved unmeasured) and the row after skipped cycles. A cycle with
    /// a fallback is not one: the current column is the current that flowed (measured, or
    /// applied where the rig has no current sense), so the held command is a command like
    /// any other for `J·α + B·ω + T_c·sgn ω = Kt·i`.
    pub gaps: Vec<bool>,
    /// Samples filled in.
    pub filled: usize,
    /// Cycles with a fallback.
    pub fallback: usize,
}

/// The samples of the motor whose measured current is the trace column `current` and whose
/// encoder count is `count` (`counts_per_rev` counts per turn): the trace on its uniform
/// grid (gaps filled in, [`MAX_GAP`]) and which samples are gaps.
pub fn motor_record(
    trace: &Trace,
    current: &str,
    count: &str,
    counts_per_rev: f64,
) -> Result<MotorRecord, ToolError> {
    let mut cols = vec![current, count];
    cols.extend(
        [FALLBACK, SKIPPED]
            .into_iter()
            .filter(|c| trace.col(c).is_some()),
    );
    let filled = trace.select(&cols)?.gaps_filled(MAX_GAP)?;
    let tr = &filled.trace;
    let record = Record::from_trace(
        tr,
        &Columns {
            current: current.into(),
            angle: Some(count.into()),
            speed: None,
            voltage: None,
            counts_per_rev: Some(counts_per_rev),
            rig_counts_per_rev: None,
            rate_hz: None,
            skip: 0.0,
            until: None,
        },
    )?;
    let flag = |name: &str| -> Vec<bool> {
        tr.col(name).map_or(vec![false; tr.len()], |c| {
            c.iter()
                .zip(&filled.rows)
                .map(|(&v, &f)| !f && v > 0.0)
                .collect()
        })
    };
    let (fallback, skipped) = (flag(FALLBACK), flag(SKIPPED));
    let gaps: Vec<bool> = (0..tr.len())
        .map(|k| filled.rows[k] || skipped[k])
        .collect();
    let mut record = record;
    bridge_angle(&mut record.theta, &gaps);
    Ok(MotorRecord {
        record,
        gaps,
        filled: filled.count(),
        fallback: fallback.iter().filter(|&&f| f).count(),
    })
}

/// Bridges the gaps of an angle record by the speed instead of the angle: the increments
/// of `theta` that touch a gap (into, within and out of it) are replaced by the straight
/// line between the clean increments on either side, and the angle after the gap follows
/// from them. The sim rig does not integrate cycles that were skipped (the angle across
/// them is one period's), hardware turns on through them: a line through the angle would
/// put a step of speed into either, the speed's line into neither (to first order).
pub fn bridge_angle(theta: &mut [f64], gaps: &[bool]) {
    let n = theta.len().min(gaps.len());
    let Some(first) = gaps[..n].iter().position(|&g| g) else {
        return;
    };
    let bad = |k: usize| gaps[k] || gaps[k - 1];
    let mut inc: Vec<f64> = (1..n).map(|k| theta[k] - theta[k - 1]).collect();
    let mut k = 1;
    while k < n {
        if !bad(k) {
            k += 1;
            continue;
        }
        let s = k;
        while k < n && bad(k) {
            k += 1;
        }
        // Increments s..k (of samples s..k) are bad; inc[j - 1] is sample j's.
        let before = (s > 1).then(|| inc[s - 2]);
        let after = (k < n).then(|| inc[k - 1]);
        let (a, b) = match (before, after) {
            (Some(a), Some(b)) => (a, b),
            (Some(a), None) => (a, a),
            (None, Some(b)) => (b, b),
            (None, None) => return,
        };
        let run = (k - s) as f64;
        for (j, v) in inc[s - 1..k - 1].iter_mut().enumerate() {
            *v = a + (j + 1) as f64 / (run + 1.0) * (b - a);
        }
    }
    for k in first.max(1)..n {
        theta[k] = theta[k - 1] + inc[k - 1];
    }
}

/// Fits the motor whose measured current is the trace column `current` and whose encoder
/// count is `count` (`counts_per_rev` counts per turn), with the torque constant `kt`
/// (N·m/A), on the samples that are not gaps ([`motor_record`]). Figures the
/// identification marks unreliable are an error (exit 2: the trace does not determine
/// them), naming the figure and why.
pub fn fit_motor(
    trace: &Trace,
    current: &str,
    count: &str,
    counts_per_rev: f64,
    kt: f64,
) -> Result<MotorFit, ToolError> {
    fit_samples(
        &motor_record(trace, current, count, counts_per_rev)?,
        current,
        count,
        kt,
    )
}

/// Fits the samples `m` of the motor whose columns are `current` and `count` (for the
/// messages) with the torque constant `kt` (N·m/A), as [`fit_motor`] does.
pub fn fit_samples(
    m: &MotorRecord,
    current: &str,
    count: &str,
    kt: f64,
) -> Result<MotorFit, ToolError> {
    let id = analyse(
        &m.record,
        &FitOptions {
            current_name: current.into(),
            kt,
            timing: CurrentTiming::Measured,
            band_hz: BAND_HZ,
            min_speed: 2.0,
            min_coherence: 0.8,
            frf: FrfMethod::Auto,
            prior: None,
            gaps: m.gaps.clone(),
        },
    )?;
    for (name, f) in id.figures() {
        if !f.reliable {
            return Err(ToolError::Runtime(format!(
                "{}: {name} of `{current}`/`{count}` is not determined by the run ({}); check the excitation of that motor",
                m.record.source,
                f.reasons.join("; ")
            )));
        }
    }
    let dt = m.record.dt;
    Ok(MotorFit {
        kt_assumed: kt,
        j: id.j.val(),
        b: id.b.val(),
        coulomb: id.coulomb.val(),
        filled: m.filled,
        fallback: m.fallback,
        left_out: widened(&m.gaps, edge_samples(BAND_HZ, dt))
            .iter()
            .filter(|&&g| g)
            .count(),
    })
}

/// Reads the trace at `path` (CSV or MDF4).
pub fn read(path: &Path) -> Result<Trace, ToolError> {
    Trace::read(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A shaft at 100 rad/s sampled at 1 kHz, with a stall of 4 cycles before row 10 as
    /// the sim rig makes it (the angle moves one period across it) and as hardware does
    /// (it moves five): bridged by the speed, the angle moves 0.1 rad every sample in both,
    /// and a record without gaps is left alone to the bit.
    #[test]
    fn the_angle_is_bridged_by_the_speed() {
        let grid = |jump: f64| -> Vec<f64> {
            // Rows 0..10 before, 4 filled in, then 10 more; a straight line through the gap.
            let mut th: Vec<f64> = (0..10).map(|k| 0.1 * k as f64).collect();
            let after = 0.9 + jump;
            for j in 1..=4 {
                th.push(0.9 + jump * j as f64 / 5.0);
            }
            th.extend((0..10).map(|k| after + 0.1 * k as f64));
            th
        };
        let mut gaps = vec![false; 24];
        for g in &mut gaps[10..14] {
            *g = true;
        }
        gaps[14] = true; // the row after the stall (flags.skipped)
        for jump in [0.1, 0.5] {
            let mut th = grid(jump);
            bridge_angle(&mut th, &gaps);
            for k in 1..th.len() {
                assert!((th[k] - th[k - 1] - 0.1).abs() < 1e-12, "{jump}: {th:?}");
            }
        }
        let clean: Vec<f64> = (0..50).map(|k| (0.37 * k as f64).sin()).collect();
        let mut same = clean.clone();
        bridge_angle(&mut same, &[false; 50]);
        assert_eq!(same, clean);
    }

    /// The samples of a realtime-like trace: rows skipped (and the row after them), a lost
    /// count, a fallback; the fallback is counted, not a gap.
    #[test]
    fn gaps_are_the_rows_filled_and_after_a_stall_not_the_fallbacks() {
        let n = 2500;
        let mut cols: Vec<(String, Vec<f64>)> = ["t", "i", "count", FALLBACK, SKIPPED]
            .iter()
            .map(|c| (c.to_string(), Vec::new()))
            .collect();
        for k in (0..n).filter(|k| !(500..503).contains(k)) {
            let t = k as f64 * 1e-3;
            let count = if k == 700 {
                f64::NAN
            } else {
                (2000.0 * t).floor()
            };
            let row = [
                t,
                0.1 * (7.0 * t).sin(),
                count,
                f64::from(k == 900),
                if k == 503 { 3.0 } else { 0.0 },
            ];
            for (c, v) in cols.iter_mut().zip(row) {
                c.1.push(v);
            }
        }
        let tr = Trace::from_columns("rt.csv", cols).unwrap();
        let m = motor_record(&tr, "i", "count", 2000.0).unwrap();
        assert_eq!(m.record.len(), n);
        let gaps: Vec<usize> = (0..n).filter(|&k| m.gaps[k]).collect();
        assert_eq!(gaps, [500, 501, 502, 503, 700]);
        assert_eq!((m.filled, m.fallback), (4, 1));
    }
}
