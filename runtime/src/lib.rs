//! The hil runtime: graph files, the iceoryx2 bus, the node API and the supervisor. It
//! knows no domain: node kinds are plug-ins that the `hil` binary registers ([`kind`]).
//!
//! - [`types`]: the plain types the graph and the kinds share (roles, launch, tunables,
//!   limits); [`signals`]: typed port schemas;
//! - [`graph`]: graph files (RON), checked with `file:line:column` errors;
//! - [`kind`]: node kinds and their registry; [`exec`] and [`recorder`] are the generic ones,
//!   [`registry`] fills a registry with them;
//! - [`frame`]: what travels over shared memory;
//! - [`bus`]: iceoryx2 services under a per-instance prefix;
//! - [`wait`]: block, spin and hybrid wait strategies;
//! - [`node`]: the trait a process implements; [`node_loop`]: the loop that runs it;
//! - [`schedule`]: when cycles start and who runs in them, computed once from the graph;
//!   [`pacing`]: realtime or lockstep, one trait;
//! - [`supervisor`]: `hil run` — spawn, tick ([`cycles`], [`accounting`]), shut down;
//! - [`inprocess`]: lockstep of built-in kinds in one process, byte-identical traces;
//! - [`lifecycle`]: generations, hot swaps and restarts; [`swaplog`]: their log;
//! - [`control`]: the control plane (`hil status`, `hil stop`, `hil swap`); [`swap`]: the
//!   client's checks before a swap;
//! - [`instance`]: the per-user folder of a running instance;
//! - [`trace`]: the trace's columns and rows; [`trace_file`]: the file they go to, CSV or
//!   MDF 4.
//! - [`limits`]: limit monitoring in the drivers;
//! - [`probe`]: observers of a running instance from outside the run;
//! - [`testing`]: the kind test kit — a kind's node from its RON config, stepped cycle by
//!   cycle with given inputs, without a bus;
//! - [`error`]: the errors of a run, each with its exit code.
//!
//! The modules form layers, each importing only those below it (docs/architecture.md,
//! "Layers"; `tests/layers.rs` checks it): the plain types, the graph, the node API, the
//! plug-in API (`kind`), then the node loop and the supervisor.

mod accounting;
pub mod bus;
pub mod clock;
pub mod control;
mod cycles;
pub mod error;
pub mod exec;
pub mod frame;
pub mod graph;
pub mod inprocess;
pub mod instance;
pub mod kind;
mod lifecycle;
pub mod limits;
pub mod node;
pub mod node_loop;
pub mod pacing;
pub mod probe;
pub mod process;
pub mod progress;
pub mod recorder;
pub mod registry;
pub mod rt;
pub mod schedule;
pub mod signals;
pub mod summary;
pub mod supervisor;
pub mod swap;
pub mod swaplog;
pub mod testing;
pub mod trace;
pub mod trace_file;
pub mod types;
pub mod wait;
