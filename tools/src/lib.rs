//! hil-tools: offline analysis of recorded traces (DESIGN §1 fidelity, §6, §7).
//!
//! - [`trace`]: reading CSV traces written by the recorder.
//! - [`compare`]: `hil compare A.csv B.csv`, real (A) against emulated (B) runs.
//! - [`impedance`]: the emulated impedance seen by the actuator, from a multisine run.
//! - [`plot`]: `hil plot` and the drawing helpers shared by the other tools.
//! - [`error`]: [`ToolError`], with exit codes 2 (input) and 1 (runtime).

#![warn(missing_docs)]

pub mod compare;
pub mod error;
pub mod impedance;
pub mod plot;
pub mod trace;

pub use error::ToolError;
