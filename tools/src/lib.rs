//! hil-tools: offline analysis of recorded traces: fidelity of an emulation, plots.
//!
//! - [`trace`]: reading CSV traces written by the recorder, with the units of their
//!   `.meta.json` sidecar.
//! - [`compare`]: `hil compare A.csv B.csv`, real (A) against emulated (B) runs.
//! - [`fidelity`]: the fidelity section of `hil compare` (`--j1`, `--jl`): impedance over
//!   frequency against the real run and the target, passivity margin of the emulated load.
//! - [`impedance`]: the emulated impedance seen by the actuator, from a multisine run (its
//!   lines found in the stimulus when not given).
//! - [`plot`]: `hil plot` and the drawing helpers shared by the other tools.
//! - [`latency`]: latency histograms of `hil bench`.
//! - [`identify`]: `hil identify`, J, B, friction and shaft stiffness of an unknown load.
//! - [`calibrate_rig`]: `hil calibrate-rig`, each motor's Kt, J, B and friction with the shaft off
//!   and a reference disc, written into the rig file.
//! - [`error`]: [`ToolError`], with exit codes 2 (input) and 1 (runtime).
//!
//! Wiring into the `hil` binary (each subcommand is an args struct and a `run`):
//!
//! ```ignore
//! #[derive(clap::Subcommand)]
//! enum Cmd {
//!     Compare(hil_tools::compare::CompareArgs),
//!     Impedance(hil_tools::impedance::ImpedanceArgs),
//!     Plot(hil_tools::plot::PlotArgs),
//!     Identify(hil_tools::identify::IdentifyArgs),
//! }
//! let result = match cmd {
//!     Cmd::Compare(a) => hil_tools::compare::run(&a),
//!     Cmd::Impedance(a) => hil_tools::impedance::run(&a),
//!     Cmd::Plot(a) => hil_tools::plot::run(&a),
//!     Cmd::Identify(a) => hil_tools::identify::run(&a),
//! };
//! if let Err(e) = result {
//!     eprintln!("error: {e}");
//!     std::process::exit(e.exit_code());
//! }
//! ```

#![warn(missing_docs)]

pub mod calibrate_rig;
pub mod compare;
pub mod error;
pub mod fidelity;
pub mod identify;
pub mod impedance;
pub mod latency;
pub mod plot;
pub mod trace;

pub use error::ToolError;
