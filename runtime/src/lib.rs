//! The hil runtime: graph files, the iceoryx2 bus, the node API and the supervisor.
//!
//! - [`graph`]: graph files (RON), checked with `file:line:column` errors;
//! - [`frame`]: what travels over shared memory;
//! - [`bus`]: iceoryx2 services under a per-instance prefix;
//! - [`wait`]: block, spin and hybrid wait strategies;
//! - [`node`]: the trait a process implements, and its loop;
//! - [`supervisor`]: `hil run` — spawn, tick, watch deadlines, shut down.

pub mod bench;
pub mod bus;
pub mod clock;
mod cycles;
pub mod frame;
pub mod graph;
pub mod node;
pub mod process;
pub mod rt;
pub mod summary;
pub mod supervisor;
pub mod wait;
