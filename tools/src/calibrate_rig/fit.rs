//! One motor of one calibration step, fitted from the step's trace with the pieces of
//! `hil identify` (plateaus, multisine, least squares): the whole drivetrain of that motor
//! (the motor alone, or with the disc), in units of the torque constant the fit is told.
//!
//! What comes out is what current and speed determine: J/Kt, B/Kt, T_c/Kt, written as
//! J, B, T_c for the Kt given (`kt_assumed`). [`super::combine`] fixes the scale.

use crate::error::ToolError;
use crate::identify::analysis::{FitOptions, FrfMethod, analyse};
use crate::identify::estimate::Value;
use crate::identify::record::{Columns, Record};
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
}

/// Longest run of missing samples (skipped cycles, lost rows, non-finite values) that the
/// fit fills in by linear interpolation: 20 cycles, 20 ms at 1 kHz. A realtime run on a
/// machine that stalls for a few ms now and then can be fitted; a longer gap is refused.
pub const MAX_GAP: usize = 20;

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
            filled: self.filled,
        }
    }
}

/// Fits the motor whose measured current is the trace column `current` and whose encoder
/// count is `count` (`counts_per_rev` counts per turn), with the torque constant `kt`
/// (N·m/A). Figures the identification marks unreliable are an error (exit 2: the trace
/// does not determine them), naming the figure and why.
pub fn fit_motor(
    trace: &Trace,
    current: &str,
    count: &str,
    counts_per_rev: f64,
    kt: f64,
) -> Result<MotorFit, ToolError> {
    let (trace, filled) = trace.gaps_filled(MAX_GAP)?;
    let trace = &trace;
    let rec = Record::from_trace(
        trace,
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
    let id = analyse(
        &rec,
        &FitOptions {
            current_name: current.into(),
            kt,
            timing: CurrentTiming::Measured,
            band_hz: 40.0,
            min_speed: 2.0,
            min_coherence: 0.8,
            frf: FrfMethod::Auto,
            prior: None,
        },
    )?;
    for (name, f) in id.figures() {
        if !f.reliable {
            return Err(ToolError::Runtime(format!(
                "{}: {name} of `{current}`/`{count}` is not determined by the run ({}); check the excitation of that motor",
                trace.path().display(),
                f.reasons.join("; ")
            )));
        }
    }
    Ok(MotorFit {
        kt_assumed: kt,
        j: id.j.val(),
        b: id.b.val(),
        coulomb: id.coulomb.val(),
        filled,
    })
}

/// Reads the trace at `path` (CSV or MDF4).
pub fn read(path: &Path) -> Result<Trace, ToolError> {
    Trace::read(path)
}
