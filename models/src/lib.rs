//! The mathematics of the rig: motors, amplifier, encoder, coupling, loads, the rig plant,
//! stimulus signals, transfer functions, the identification speed loop and excitation, and
//! parameter files. No IPC: everything here is
//! plain, deterministic Rust that unit tests and the driver and model processes share.
//! SI units throughout (rad, rad/s, N·m, A, V, kg·m², s).

pub mod amplifier;
pub mod coupling;
pub mod emulation;
pub mod encoder;
pub mod estimate;
pub mod identification;
pub mod load;
pub mod motor;
pub mod params;
pub mod random;
pub mod rig;
pub mod signal;
pub mod speed_loop;
pub mod table;
pub mod tf;

pub use amplifier::{AmplifierMode, AmplifierParams};
pub use coupling::CouplingParams;
pub use encoder::{Encoder, EncoderParams, QuadratureDecoder};
pub use load::{ActiveTorque, Load, LoadSpec, load_spec_file};
pub use motor::MotorParams;
pub use params::{FieldError, ParamError, Validate, load_ron, load_validated, locate, parse_ron};
pub use rig::{
    IntegratorMethod, IntegratorParams, IntegratorStats, NoiseParams, Rig, RigInput, RigParams,
    RigSensors, RigState,
};
pub use signal::{Signal, SignalSpec};
pub use tf::{Complex, DiscreteTransferFunction, TransferFunction, zoh_discretize};
