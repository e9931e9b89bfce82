//! Kinds that compute (drivers are in `hil_drivers`, the recorder in `hil_runtime`):
//!
//! - [`stimulus`]: the actuator test signal td;
//! - [`load_model`]: the load emulator (publishes the load-motor current);
//! - [`speed_loop`]: the identification speed loop (plateaus, excitation added);
//! - [`pass`]: copies its input to its output (benchmarks, wiring tests).

pub mod load_model;
pub mod pass;
pub mod speed_loop;
pub mod stimulus;
