//! `hil calibrate-rig`: each motor of the rig identified on its own (shaft off), the
//! absolute torque scale from a reference disc of known inertia, and the rig file rewritten
//! with the identified values (docs/calibration.md).
//!
//! On a coupled shaft only the sums J₁ + J₂, B₁ + B₂, T_c1 + T_c2 are observable, and
//! current and speed give every figure only over Kt; the steps of [`combine`] separate the
//! motors and fix the scale. This crate does the part that reads traces: the [fit](fit) of
//! each motor in each step (the pieces of `hil identify`), the [combination](combine), the
//! [reference disc](disc) file, [CALIBRATED.ron](write), the [drift check](check) and the
//! [plot](plot) of the fits. It
//! never reads the simulated rig's parameter files: only the traces of the runs, the rig
//! file the emulator is given (`--rig`, for its Kt₀ and everything not calibrated) and the
//! disc. Running the steps (a graph, the runtime, the operator's prompts) is the `hil`
//! binary's.

pub mod check;
pub mod combine;
pub mod disc;
pub mod fit;
pub mod plot;
pub mod write;

use std::path::PathBuf;

/// `hil calibrate-rig`: run a calibration experiment and write the calibrated rig file.
#[derive(Debug, Clone, clap::Args)]
pub struct CalibrateRigArgs {
    /// The calibration experiment (e.g. graphs/calibrate_rig.ron): one rig, a `SpeedLoop`
    /// on each motor, a recorder of the rig's sensors.
    #[arg(value_name = "GRAPH")]
    pub graph: PathBuf,
    /// The rig file the emulator is given (its motors are replaced; Kt₀ of the fits).
    #[arg(long, value_name = "RIG.ron", required_unless_present = "check")]
    pub rig: Option<PathBuf>,
    /// Where to write the calibrated rig file.
    #[arg(long, value_name = "CALIBRATED.ron", required_unless_present = "check")]
    pub out: Option<PathBuf>,
    /// Re-run the first step briefly and say whether the rig still matches this calibrated
    /// file (each figure within its uncertainty); exit 1 naming what moved.
    #[arg(long, value_name = "CALIBRATED.ron", conflicts_with_all = ["rig", "out"])]
    pub check: Option<PathBuf>,
    /// The reference disc (default: ../loads/reference_disc.ron next to the graph).
    #[arg(long, value_name = "DISC.ron")]
    pub disc: Option<PathBuf>,
    /// Folder for the steps' traces (default: next to --out, or to --check's file).
    #[arg(long, value_name = "DIR")]
    pub trace_dir: Option<PathBuf>,
    /// Override the graph's mode: `realtime` runs the steps at the graph's rate on the wall
    /// clock (as on hardware), `lockstep` as fast as they go.
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    pub mode: Option<String>,
    /// Run every node in the `hil` process (lockstep graphs only; the same traces).
    #[arg(long)]
    pub in_process: bool,
    /// Instance name of the runs (runs with distinct names never meet).
    #[arg(long, default_value = "calibrate-rig", value_name = "NAME")]
    pub instance: String,
    /// Run only this step (1–3) on hardware, keeping its trace; the others' traces are
    /// read from --trace-dir (for one step at a time with the operator in between).
    #[arg(long, value_name = "N")]
    pub step: Option<usize>,
    /// Do not wait for the operator between steps on hardware (the set-up is already
    /// right, or a script does it).
    #[arg(long)]
    pub yes: bool,
    /// Write the calibration (every step's fits, the combined figures) as JSON.
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
    /// Draw the fits (.png or .svg by the extension): one panel per step and motor, the
    /// measured speed against the fitted model's driven by the measured current, the
    /// current under it.
    #[arg(long, value_name = "PNG|SVG")]
    pub plot: Option<PathBuf>,
    /// Length of the `--check` run, s (the first step's plateaus and part of its excitation).
    #[arg(long, default_value_t = 19.76, value_name = "SECONDS")]
    pub check_duration: f64,
}
