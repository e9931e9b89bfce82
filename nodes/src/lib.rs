//! Built-in processes other than drivers:
//!
//! - [`stimulus`]: the actuator test signal td;
//! - [`load_model`]: the load emulator (publishes the load-motor current);
//! - [`recorder`]: writes the CSV trace, off the critical path.

pub mod load_model;
pub mod recorder;
pub mod stimulus;
