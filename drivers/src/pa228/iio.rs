//! Linux IIO voltage channels: DAC outputs (`out_voltageN_raw`) and ADC inputs
//! (`in_voltageN_raw`).
//!
//! The kernel ABI: the value in millivolts is `(raw + offset) · scale`. `scale` and `offset`
//! are per channel (`out_voltage0_scale`) or shared by all channels of that type
//! (`out_voltage_scale`); the per-channel attribute wins. `offset` is absent when it is 0;
//! `scale` must be there (without it the raw code has no unit). Both are read once at open.
//! A DAC may have `out_voltageN_powerdown`; it is cleared after the zero code is written.

use super::error::Pa228Error;
use super::sysfs::{Access, ValueFile, check_access};
use std::path::{Path, PathBuf};

/// Direction of an IIO channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dir {
    /// `in_` (ADC).
    In,
    /// `out_` (DAC).
    Out,
}

impl Dir {
    fn prefix(self) -> &'static str {
        match self {
            Dir::In => "in",
            Dir::Out => "out",
        }
    }
}

/// Path of the per-channel attribute `attr` of voltage channel `ch`, e.g.
/// `…/out_voltage0_raw`.
pub fn channel_attr(dev: &Path, dir: Dir, ch: u32, attr: &str) -> PathBuf {
    dev.join(format!("{}_voltage{ch}_{attr}", dir.prefix()))
}

/// Path of the attribute `attr` shared by all voltage channels, e.g. `…/out_voltage_scale`.
pub fn shared_attr(dev: &Path, dir: Dir, attr: &str) -> PathBuf {
    dev.join(format!("{}_voltage_{attr}", dir.prefix()))
}

/// The file that holds `attr` for channel `ch`: the per-channel one if present, else the
/// shared one, else `None`.
pub fn find_attr(dev: &Path, dir: Dir, ch: u32, attr: &str) -> Option<PathBuf> {
    [
        channel_attr(dev, dir, ch, attr),
        shared_attr(dev, dir, attr),
    ]
    .into_iter()
    .find(|p| p.exists())
}

/// Scale (mV per code) and offset (codes) of channel `ch`.
pub fn scale_offset(dev: &Path, dir: Dir, ch: u32) -> Result<(f64, f64), Pa228Error> {
    let scale_path = find_attr(dev, dir, ch, "scale").ok_or_else(|| Pa228Error::NotFound {
        path: channel_attr(dev, dir, ch, "scale"),
        message: format!(
            "missing, and so is {}: without a scale the raw codes have no unit",
            shared_attr(dev, dir, "scale").display()
        ),
    })?;
    let scale = ValueFile::open(&scale_path, Access::Read)?.read_f64()?;
    if scale == 0.0 {
        return Err(Pa228Error::Setup {
            path: scale_path,
            message: "scale is 0 mV per code; expected a non-zero scale".into(),
        });
    }
    let offset = match find_attr(dev, dir, ch, "offset") {
        Some(p) => ValueFile::open(&p, Access::Read)?.read_f64()?,
        None => 0.0,
    };
    Ok((scale, offset))
}

/// Raw code → volts: `(raw + offset)·scale/1000`.
pub fn code_to_volts(code: i64, scale_mv: f64, offset: f64) -> f64 {
    (code as f64 + offset) * scale_mv * 1e-3
}

/// Volts → the nearest raw code, `round(1000·v/scale − offset)`, clamped to `[lo, hi]`;
/// NaN gives the code nearest 0 V within the range.
pub fn volts_to_code(v: f64, scale_mv: f64, offset: f64, (lo, hi): (i64, i64)) -> i64 {
    let v = if v.is_nan() { 0.0 } else { v };
    let c = (v * 1e3 / scale_mv - offset).round();
    if c <= lo as f64 {
        lo
    } else if c >= hi as f64 {
        hi
    } else {
        c as i64
    }
}

/// A DAC output channel, its raw file open for writing.
#[derive(Debug)]
pub struct DacChannel {
    raw: ValueFile,
    scale_mv: f64,
    offset: f64,
    codes: (i64, i64),
    powerdown: Option<PathBuf>,
}

impl DacChannel {
    /// Opens `out_voltage{ch}_raw` of the device folder `dev` and reads its scale and
    /// offset; `codes` is the DAC's valid code range.
    pub fn open(dev: &Path, ch: u32, codes: (i64, i64)) -> Result<DacChannel, Pa228Error> {
        let raw = ValueFile::open(&channel_attr(dev, Dir::Out, ch, "raw"), Access::Write)?;
        let (scale_mv, offset) = scale_offset(dev, Dir::Out, ch)?;
        let pd = channel_attr(dev, Dir::Out, ch, "powerdown");
        let powerdown = pd.exists().then_some(pd);
        Ok(DacChannel {
            raw,
            scale_mv,
            offset,
            codes,
            powerdown,
        })
    }

    /// The code for `v` volts, clamped to the code range.
    pub fn code_for(&self, v: f64) -> i64 {
        volts_to_code(v, self.scale_mv, self.offset, self.codes)
    }

    /// The volts code `c` gives.
    pub fn volts_of(&self, c: i64) -> f64 {
        code_to_volts(c, self.scale_mv, self.offset)
    }

    /// Writes a code.
    pub fn write(&self, code: i64) -> Result<(), Pa228Error> {
        self.raw.write_i64(code)
    }

    /// Clears `out_voltageN_powerdown` if the channel has one (after the zero code is set).
    pub fn power_up(&self) -> Result<(), Pa228Error> {
        match &self.powerdown {
            Some(p) => ValueFile::open(p, Access::Write)?.write_i64(0),
            None => Ok(()),
        }
    }

    /// The raw file.
    pub fn raw(&self) -> &ValueFile {
        &self.raw
    }
}

/// An ADC input channel, its raw file open for reading.
#[derive(Debug)]
pub struct AdcChannel {
    raw: ValueFile,
    scale_mv: f64,
    offset: f64,
}

impl AdcChannel {
    /// Opens `in_voltage{ch}_raw` of `dev` and reads its scale and offset.
    pub fn open(dev: &Path, ch: u32) -> Result<AdcChannel, Pa228Error> {
        let raw = ValueFile::open(&channel_attr(dev, Dir::In, ch, "raw"), Access::Read)?;
        let (scale_mv, offset) = scale_offset(dev, Dir::In, ch)?;
        Ok(AdcChannel {
            raw,
            scale_mv,
            offset,
        })
    }

    /// Reads the input, V.
    pub fn read_volts(&self) -> Result<f64, Pa228Error> {
        Ok(code_to_volts(
            self.raw.read_i64()?,
            self.scale_mv,
            self.offset,
        ))
    }
}

/// Checks what [`DacChannel::open`] or [`AdcChannel::open`] needs without opening for
/// good: the raw file (writable or readable) and a readable, numeric scale.
pub fn check_channel(dev: &Path, dir: Dir, ch: u32) -> Result<(), Pa228Error> {
    let access = match dir {
        Dir::Out => Access::Write,
        Dir::In => Access::Read,
    };
    let raw = channel_attr(dev, dir, ch, "raw");
    check_access(&raw, access)?;
    if dir == Dir::In {
        ValueFile::open(&raw, Access::Read)?.read_i64()?;
    }
    scale_offset(dev, dir, ch).map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_clamp() {
        // 16-bit bipolar ±10 V: scale 20000/65536 mV, offset −32768.
        let s = 20000.0 / 65536.0;
        let r = (0, 65535);
        assert_eq!(volts_to_code(0.0, s, -32768.0, r), 32768);
        assert_eq!(volts_to_code(20.0, s, -32768.0, r), 65535);
        assert_eq!(volts_to_code(-20.0, s, -32768.0, r), 0);
        assert_eq!(volts_to_code(f64::NAN, s, -32768.0, r), 32768);
        let c = volts_to_code(1.234, s, -32768.0, r);
        assert!((code_to_volts(c, s, -32768.0) - 1.234).abs() <= 0.5 * s * 1e-3);
    }
}
