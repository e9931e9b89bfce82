//! Driver kinds: they own the I/O of a rig. Each samples its sensors at the cycle start
//! and applies the commands of the cycle by the deadline, clamped to the limits, with zero
//! output on start, stop, error, watchdog expiry and signals.
//!
//! - [`sim_rig`]: the simulated rig (plant physics of `hil_models::rig`);
//! - [`pa228`]: the hardware layer of a real rig (PA228 amplifiers, IIO DACs and ADCs,
//!   Linux counters);
//! - [`pa228_rig`]: the hardware rig (`Pa228Rig`), the ports of `SimRig` on [`pa228`];
//! - [`rig_ports`]: the ports every rig driver has;
//! - [`loopback`]: a driver without hardware or plant, for benchmarks.

pub mod loopback;
pub mod pa228;
pub mod pa228_rig;
pub mod rig_ports;
pub mod sim_rig;
