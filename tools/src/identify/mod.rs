//! `hil identify`: J, B, Coulomb friction (and the shaft stiffness of a flexible shaft) of
//! an unknown load, from a recorded trace of current and encoder angle (or speed).
//!
//! What is measured is everything the shaft carries: the actuator, the shaft and the far
//! side. With `--rig RIGFILE` the rig file's actuator (and load motor) are subtracted and
//! the figures describe the load alone; without it they describe the whole drivetrain. The
//! output says which.
//!
//! Estimators (one file each): the [non-causal smoother](smoother) for speed and
//! acceleration; the [frequency response](frf) by H1 with coherence or a [sine fit per
//! step](stepped) of a stepped sine; the [time-domain least squares](least_squares) of
//! `J·α + B·ω + T_c·sgn ω = Kt·i`; the [plateaus](plateaus) for B and T_c; the
//! [high-frequency asymptote](asymptote) for J; the [two-mass fit](two_mass) for a flexible
//! shaft; the [paper's route](voltage_route) under voltage drive. [`analysis`] runs them and
//! judges every figure; [`report`], [`spec_out`] and [`bode`] write the results.
//!
//! The fitting takes a [`record::Record`] and [`analysis::FitOptions`], not the command
//! line. `hil identify --graph GRAPH` (run the excitation on a rig, then fit the trace it
//! recorded) is the `hil` binary's: running a graph needs the node kinds it registers and
//! the runtime, which this crate of offline tools does not depend on. It runs the graph to
//! a trace, fills in the columns and the rig file from the graph's `SpeedLoop` and rig
//! nodes, and calls [`run_on`].

pub mod analysis;
pub mod asymptote;
pub mod bode;
pub mod estimate;
pub mod fit;
pub mod frf;
pub mod least_squares;
pub mod plateaus;
pub mod prior;
pub mod record;
pub mod report;
pub mod smoother;
pub mod spec_out;
pub mod stepped;
pub mod timing;
pub mod two_mass;
pub mod voltage_route;

use std::path::{Path, PathBuf};

use crate::error::ToolError;
use crate::trace::Trace;
use analysis::{FitOptions, FrfMethod, analyse};
use prior::RigPrior;
use record::{Columns, Record};
use report::Identification;
use timing::CurrentTiming;

/// `hil identify`: identify J, B, Coulomb friction (and K_s) from a recorded trace.
#[derive(Debug, Clone, clap::Args)]
#[command(group(clap::ArgGroup::new("motion").args(["angle", "speed"])))]
pub struct IdentifyArgs {
    /// Recorded trace (CSV written by `hil run`, or any CSV with a header row).
    #[arg(
        long,
        value_name = "TRACE.csv",
        required_unless_present = "graph",
        conflicts_with = "graph"
    )]
    pub trace: Option<PathBuf>,
    /// Run this graph (a `SpeedLoop` node, its rig and a recorder) first, in lockstep on
    /// the sim rig and in the graph's own mode on hardware, then fit the trace it records;
    /// --current, --angle and --rig default to the graph's rig and speed-loop nodes.
    #[arg(long, value_name = "GRAPH")]
    pub graph: Option<PathBuf>,
    /// With --graph: write the run's trace here instead of the recorder's path.
    #[arg(long, value_name = "TRACE.csv", requires = "graph")]
    pub trace_out: Option<PathBuf>,
    /// With --graph: instance name of the run (runs with distinct names never meet).
    #[arg(long, default_value = "identify", value_name = "NAME")]
    pub instance: String,
    /// With --graph on a lockstep run: run every node in the `hil` process (built-in kinds
    /// only; the same trace as the graph's processes, much faster).
    #[arg(long, requires = "graph")]
    pub in_process: bool,
    /// Column of the actuator current, A.
    #[arg(long, value_name = "COL", required_unless_present = "graph")]
    pub current: Option<String>,
    /// Column of the encoder angle: rad, or counts with --counts-per-rev (or --rig).
    #[arg(long, value_name = "COL", required_unless_present_any = ["speed", "graph"])]
    pub angle: Option<String>,
    /// Column of the shaft speed, rad/s (integrated to an angle), instead of --angle.
    #[arg(long, value_name = "COL")]
    pub speed: Option<String>,
    /// Actuator torque constant Kt, N·m/A (default: the rig file's actuator).
    #[arg(long, value_name = "N·m/A")]
    pub kt: Option<f64>,
    /// Sampling rate, Hz, for a trace without a `t` column.
    #[arg(long, value_name = "HZ")]
    pub rate_hz: Option<f64>,
    /// The angle column holds encoder counts, this many per revolution (e.g. 2000).
    #[arg(long, value_name = "N")]
    pub counts_per_rev: Option<f64>,
    /// Rig file (params/*.ron): its actuator (and load motor) are subtracted to give the
    /// load alone; also the default Kt and encoder resolution.
    #[arg(long, value_name = "RIGFILE")]
    pub rig: Option<PathBuf>,
    /// Column of the drive voltage (V at the amplifier input) for the paper's route under
    /// voltage drive (needs --rig for R, L and Ke).
    #[arg(long, value_name = "COL")]
    pub voltage: Option<String>,
    /// What a current sample stands for: measured at the sample (the current of the
    /// period before it), a command (held over the period after it), or an instant value.
    #[arg(long, value_enum, default_value_t = CurrentTiming::Measured)]
    pub current_timing: CurrentTiming,
    /// Band of the time-domain fit, Hz (the smoother's cut-off).
    #[arg(long, default_value_t = 40.0, value_name = "HZ")]
    pub band_hz: f64,
    /// Samples slower than this are not used (stiction, speed sign), rad/s.
    #[arg(long, default_value_t = 2.0, value_name = "RAD/S")]
    pub min_speed: f64,
    /// Coherence below which the frequency response is not trusted.
    #[arg(long, default_value_t = 0.8, value_name = "GAMMA2")]
    pub min_coherence: f64,
    /// How to measure the frequency response.
    #[arg(long, value_enum, default_value_t = FrfMethod::Auto)]
    pub frf: FrfMethod,
    /// Time dropped from the start of the trace, s.
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub skip: f64,
    /// Rows later than this (s from the first row) are dropped.
    #[arg(long, value_name = "SECONDS")]
    pub until: Option<f64>,
    /// Write the identified load as a load spec (RON) that `LoadModel` takes.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Write a Bode plot (.png or .svg): measured points and the fitted model.
    #[arg(long, value_name = "PNG|SVG")]
    pub plot: Option<PathBuf>,
    /// Write the report as JSON (`j`, `b`, `coulomb`, `ks`: {value, std, ...}, method).
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
}

/// Identifies the trace at `trace` with the settings of `args` (no printing, no files).
pub fn identify_file(trace: &Path, args: &IdentifyArgs) -> Result<Identification, ToolError> {
    let current = args.current.clone().ok_or_else(|| {
        ToolError::Input("give the column of the actuator current with --current COL.".into())
    })?;
    if args.angle.is_none() && args.speed.is_none() {
        return Err(ToolError::Input(
            "give the column of the encoder angle with --angle COL, or of the speed with --speed COL.".into(),
        ));
    }
    let prior = args.rig.as_deref().map(RigPrior::load).transpose()?;
    let kt = match (args.kt, &prior) {
        (Some(k), _) => k,
        (None, Some(p)) => p.kt,
        (None, None) => {
            return Err(ToolError::Input(
                "give the actuator's torque constant with --kt VALUE (N·m/A), or a rig file with --rig RIGFILE.".into(),
            ));
        }
    };
    if !(args.min_speed.is_finite() && args.min_speed >= 0.0) {
        return Err(ToolError::Input(format!(
            "--min-speed {} is not valid; give a non-negative speed in rad/s, e.g. 2.",
            args.min_speed
        )));
    }
    if !(args.min_coherence > 0.0 && args.min_coherence < 1.0) {
        return Err(ToolError::Input(format!(
            "--min-coherence {} is not valid; give a coherence strictly between 0 and 1, e.g. 0.8.",
            args.min_coherence
        )));
    }
    let tr = Trace::read(trace)?;
    let rec = Record::from_trace(
        &tr,
        &Columns {
            current: current.clone(),
            angle: args.angle.clone(),
            speed: args.speed.clone(),
            voltage: args.voltage.clone(),
            counts_per_rev: args.counts_per_rev,
            rig_counts_per_rev: prior.as_ref().map(|p| p.counts_per_rev),
            rate_hz: args.rate_hz,
            skip: args.skip,
            until: args.until,
        },
    )?;
    let opts = FitOptions {
        current_name: current,
        kt,
        timing: args.current_timing,
        band_hz: args.band_hz,
        min_speed: args.min_speed,
        min_coherence: args.min_coherence,
        frf: args.frf,
        prior,
        gaps: Vec::new(),
    };
    analyse(&rec, &opts)
}

/// Identifies the trace at `trace`, prints the result and writes the files `args` asks
/// for (JSON first, then the plot, then the load spec).
pub fn run_on(trace: &Path, args: &IdentifyArgs) -> Result<Identification, ToolError> {
    let id = identify_file(trace, args)?;
    print!("{}", id.text());
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&id)
            .map_err(|e| ToolError::Runtime(format!("cannot encode the report as JSON ({e}).")))?;
        write(p, &(text + "\n"), "JSON report")?;
    }
    if let Some(p) = &args.plot {
        make_parent(p)?;
        bode::plot(
            p,
            &id,
            1.0 / id.source.rate_hz,
            args.current_timing.shift(),
            args.min_coherence,
        )?;
        println!("wrote {}", p.display());
    }
    if let Some(p) = &args.out {
        let (_, text) = spec_out::load_spec(&id)
            .map_err(|e| ToolError::Runtime(format!("{}: not written: {e}.", p.display())))?;
        write(p, &text, "load spec")?;
    }
    if !id.reliable {
        eprintln!(
            "warning: the identification is unreliable ({}); see the reasons printed above.",
            id.figures()
                .iter()
                .filter(|(_, f)| !f.reliable)
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(id)
}

fn write(p: &Path, text: &str, what: &str) -> Result<(), ToolError> {
    make_parent(p)?;
    std::fs::write(p, text).map_err(|e| {
        ToolError::Runtime(format!("{}: cannot write the {what} ({e}).", p.display()))
    })?;
    println!("wrote {}", p.display());
    Ok(())
}

/// Creates the folder an output file goes into (`out/` of a fresh checkout).
fn make_parent(p: &Path) -> Result<(), ToolError> {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => std::fs::create_dir_all(d).map_err(|e| {
            ToolError::Runtime(format!("{}: cannot create the folder ({e}).", d.display()))
        }),
        _ => Ok(()),
    }
}

/// Runs `hil identify --trace ...` (`--graph` is run by the `hil` binary, which then calls
/// [`run_on`]).
pub fn run(args: &IdentifyArgs) -> Result<(), ToolError> {
    if args.graph.is_some() {
        return Err(ToolError::Input(
            "--graph runs a graph, which the `hil` binary does (`hil identify --graph GRAPH`); here give a recorded trace with --trace TRACE.csv.".into(),
        ));
    }
    let trace = args.trace.as_deref().ok_or_else(|| {
        ToolError::Input("give the recorded trace with --trace TRACE.csv.".into())
    })?;
    run_on(trace, args).map(|_| ())
}
