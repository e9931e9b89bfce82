//! Kinds that compute (drivers are in `hil_drivers`, the recorder in `hil_runtime`):
//!
//! - [`stimulus`]: the actuator test signal td;
//! - [`load_model`]: the load emulator (publishes the load-motor current).

pub mod load_model;
pub mod stimulus;
