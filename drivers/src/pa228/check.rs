//! `hil check` for a PA228 rig: every named device and channel exists and can be read or
//! written as the I/O object needs, without writing anything.

use super::config::{EStopConfig, EncoderConfig, Pa228Config};
use super::counter::check_count;
use super::drive::Drive;
use super::error::Pa228Error;
use super::gpio::GpioInput;
use super::iio::{DacChannel, Dir, channel_attr, check_channel};
use super::io::ceiling_problem;
use super::sysfs::{Access, Bus, ValueFile, check_access, find_device, under_root};
use std::path::Path;

/// Every problem with the devices of `cfg` under `device_root` for samples every `dt` s,
/// each naming its file and what is wrong; empty when
/// [`Pa228Io::open`](super::Pa228Io::open) would find everything.
pub fn check(cfg: &Pa228Config, device_root: &Path, dt: f64) -> Vec<Pa228Error> {
    let mut problems = Vec::new();
    if let Err(e) = cfg.estimator.validate(dt) {
        problems.push(Pa228Error::Config(format!("field `estimator`: {e}")));
    }
    for (_, axis) in cfg.axes() {
        match find_device(device_root, Bus::Iio, &axis.dac.device) {
            Ok(dev) => {
                let ch = axis.dac.channel;
                match check_channel(&dev, Dir::Out, ch) {
                    Ok(()) => {
                        if let Err(e) = DacChannel::open(&dev, ch, axis.dac.codes)
                            .and_then(|d| Drive::new(d, &axis.amplifier, axis.dac.codes))
                        {
                            problems.push(e);
                        }
                        let pd = channel_attr(&dev, Dir::Out, ch, "powerdown");
                        if pd.exists()
                            && let Err(e) = check_access(&pd, Access::Write)
                        {
                            problems.push(e);
                        }
                    }
                    Err(e) => problems.push(e),
                }
            }
            Err(e) => problems.push(e),
        }
        let enc = &axis.encoder;
        match find_device(device_root, Bus::Counter, &enc.device) {
            Ok(dev) => {
                let found = check_count(&dev, enc.count, enc.ceiling, enc.index_signal);
                if found.is_empty()
                    && let Err(e) = check_ceiling(&dev, enc, cfg.max_speed, dt)
                {
                    problems.push(e);
                }
                problems.extend(found);
            }
            Err(e) => problems.push(e),
        }
        if let Some(s) = &axis.current_sense {
            match find_device(device_root, Bus::Iio, &s.device) {
                Ok(dev) => {
                    if let Err(e) = check_channel(&dev, Dir::In, s.channel) {
                        problems.push(e);
                    }
                }
                Err(e) => problems.push(e),
            }
        }
    }
    match &cfg.estop {
        Some(EStopConfig::Gpio { path, .. }) => {
            if let Err(e) = GpioInput::open(&under_root(device_root, path)) {
                problems.push(e);
            }
        }
        Some(EStopConfig::Iio {
            device, channel, ..
        }) => match find_device(device_root, Bus::Iio, device) {
            Ok(dev) => {
                if let Err(e) = check_channel(&dev, Dir::In, *channel) {
                    problems.push(e);
                }
            }
            Err(e) => problems.push(e),
        },
        None => {}
    }
    // Two axes on one missing device give the same problem twice: keep the first.
    let mut seen = std::collections::HashSet::new();
    problems.retain(|p| seen.insert(p.to_string()));
    problems
}

/// The problems found by [`check`] under `device_root` as one message: how many, then one
/// line per problem, each naming its file.
pub fn describe(problems: &[Pa228Error], device_root: &Path) -> String {
    let hint = if device_root == Path::new("/") {
        " (the real devices; `--device-root DIR` takes them from a fake tree)"
    } else {
        ""
    };
    let what = match problems.len() {
        1 => "a problem".to_string(),
        n => format!("{n} problems"),
    };
    let mut s = format!(
        "{what} with the PA228 devices under {}{hint}:",
        device_root.display()
    );
    for p in problems {
        s.push_str("\n  ");
        s.push_str(&p.to_string());
    }
    s
}

/// The count of `dev` can tell the direction of the largest change per sample.
fn check_ceiling(
    dev: &Path,
    enc: &EncoderConfig,
    max_speed: f64,
    dt: f64,
) -> Result<(), Pa228Error> {
    let path = super::counter::count_dir(dev, enc.count).join("ceiling");
    let ceiling = match enc.ceiling {
        Some(c) => Some(c),
        None if path.exists() => Some(ValueFile::open(&path, Access::Read)?.read_u64()?),
        None => None,
    };
    let modulus = ceiling.map_or(1u128 << 64, |c| c as u128 + 1);
    match ceiling_problem(&path, modulus, enc.encoder().q(), max_speed, dt) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
