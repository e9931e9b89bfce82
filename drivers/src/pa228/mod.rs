//! The PA228 rig on Linux: PA228 transconductance amplifiers driven by IIO DAC channels,
//! 500-CPR encoders read by Linux counter devices, optional IIO current-sense channels and
//! an e-stop input. A library for the `Pa228Rig` driver node, `hil check` and
//! `hil calibrate`; every device path is taken under a *device root* so that a fake sysfs
//! tree can stand in for the hardware.
//!
//! - [`config`]: the RON configuration ([`Pa228Config`]);
//! - [`sysfs`]: value files opened once, `pread`/`pwrite`, device lookup by name;
//! - [`iio`], [`counter`], [`gpio`]: the three kinds of devices;
//! - [`drive`]: amps → DAC code with limit, polarity, offset and range;
//! - [`estop`]: the latched e-stop input;
//! - [`safety`]: zero current from signal handlers, panics and the dead-man thread;
//! - [`io`]: the I/O object [`Pa228Io`] (open, sample, actuate, zero);
//! - [`frame`]: samples and their frames on the rig ports;
//! - [`check`](mod@check): what `hil check` verifies;
//! - [`calibrate`](mod@calibrate): zero offsets and directions, written back to the file.

pub mod calibrate;
pub mod check;
pub mod config;
pub mod counter;
pub mod drive;
pub mod error;
pub mod estop;
pub mod frame;
pub mod gpio;
pub mod iio;
pub mod io;
pub mod safety;
pub mod sysfs;

pub use calibrate::{Calibration, CalibrationPlan, Wait, WallClock, calibrate, write_back};
pub use check::{check, describe};
pub use config::Pa228Config;
pub use error::Pa228Error;
pub use frame::{Applied, AxisSample, Sample};
pub use io::Pa228Io;
