//! `hil calibrate CONFIG`: measures the zero-current DAC offsets, the encoder directions and
//! the load motor's polarity of a PA228 rig (`hil_drivers::pa228::calibrate`) and writes
//! them into the configuration file in place, leaving the DACs at the measured zero-current
//! codes.

use crate::bad;
use hil_drivers::pa228::{self, CalibrationPlan, Pa228Config, Pa228Io, WallClock};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `hil calibrate`.
#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// PA228 configuration file (RON); the measured values are written into it.
    config: PathBuf,
    /// Prefix every device path with this folder (a fake sysfs tree).
    #[arg(long)]
    device_root: Option<PathBuf>,
    /// Current of the direction pushes, A.
    #[arg(long, default_value_t = CalibrationPlan::default().push_current)]
    push_current: f64,
    /// Sample rate of the procedure, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Print what was measured without writing the file.
    #[arg(long)]
    dry_run: bool,
}

/// Runs `hil calibrate`: exit 2 for a bad file, argument or missing device (nothing
/// moves), 1 when the procedure fails (the outputs are at zero).
pub fn run(a: &CalibrateArgs) -> ExitCode {
    if !(a.rate_hz.is_finite() && a.rate_hz > 0.0) {
        return bad(format!(
            "--rate-hz must be a positive rate in Hz, got {}",
            a.rate_hz
        ));
    }
    let cfg = match Pa228Config::load(&a.config) {
        Ok(c) => c,
        Err(e) => return bad(e),
    };
    let plan = CalibrationPlan {
        push_current: a.push_current,
        ..CalibrationPlan::default()
    };
    let limit = cfg
        .actuator
        .amplifier
        .i_limit
        .min(cfg.load_motor.amplifier.i_limit);
    if !(a.push_current > plan.probe_current && a.push_current <= limit) {
        return bad(format!(
            "--push-current must be above the probe current {} A and at most the current limit {limit} A, got {}",
            plan.probe_current, a.push_current
        ));
    }
    if !a.dry_run
        && let Err(e) = std::fs::OpenOptions::new().append(true).open(&a.config)
    {
        return bad(format!(
            "{}: cannot be written ({e}); the calibrated values go into it (or use --dry-run)",
            a.config.display()
        ));
    }
    let dt = 1.0 / a.rate_hz;
    let root = a.device_root.as_deref().unwrap_or(Path::new("/"));
    let problems = pa228::check(&cfg, root, dt);
    if !problems.is_empty() {
        return bad(format!(
            "{}: {}",
            a.config.display(),
            pa228::describe(&problems, root)
        ));
    }
    let result = Pa228Io::open(&cfg, root, dt)
        .and_then(|mut io| pa228::calibrate(&mut io, &cfg, &plan, &mut WallClock::default()));
    let cal = match result {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: calibration failed, outputs at zero current: {e}");
            return ExitCode::from(1);
        }
    };
    println!("{cal}");
    // The DACs hold the zero codes of the old offsets: open with the measured ones, which
    // writes their zero codes (and again on close).
    if let Err(e) = Pa228Io::open(&cal.apply(&cfg), root, dt) {
        eprintln!("error: cannot write the calibrated zero-current codes: {e}");
        return ExitCode::from(1);
    }
    if a.dry_run {
        println!("--dry-run: {} not changed", a.config.display());
        return ExitCode::SUCCESS;
    }
    match pa228::write_back(&a.config, &cal) {
        Ok(()) => {
            println!("wrote the calibrated values into {}", a.config.display());
            ExitCode::SUCCESS
        }
        Err(e) => bad(e),
    }
}
