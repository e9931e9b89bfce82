//! One amplifier drive: amps (or volts at the amplifier input) → DAC code, with the current
//! limit, the polarity, the zero offset and the DAC range.
//!
//! For a current `i` (A): clamp to ±`i_limit` (NaN → 0), `u = i/gain` (V at the amplifier
//! input), DAC volts `v = polarity·u + zero_offset_v`, code = nearest DAC code clamped to
//! the DAC range. What is applied is computed back from the code: `u = polarity·(v(code) −
//! zero_offset_v)`, `i = gain·u`; when rounding would put `|i|` above the limit the code
//! steps one toward the zero code.

use super::config::AmplifierConfig;
use super::error::Pa228Error;
use super::iio::DacChannel;

/// A command as applied to one amplifier.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DriveOut {
    /// DAC code written.
    pub code: i64,
    /// Voltage at the amplifier input, V (relative to its zero offset).
    pub u: f64,
    /// Current commanded from the amplifier, A (`gain·u`).
    pub i: f64,
}

/// One DAC channel and the amplifier behind it.
#[derive(Debug)]
pub struct Drive {
    dac: DacChannel,
    gain: f64,
    pol: f64,
    zero_v: f64,
    i_limit: f64,
    zero_code: i64,
}

impl Drive {
    /// Builds the drive; the zero offset must be within the DAC's range (else the DAC cannot
    /// give zero current and this is an error naming the raw file).
    pub fn new(
        dac: DacChannel,
        amp: &AmplifierConfig,
        codes: (i64, i64),
    ) -> Result<Drive, Pa228Error> {
        let zero_code = dac.code_for(amp.zero_offset_v);
        let (a, b) = (dac.volts_of(codes.0), dac.volts_of(codes.1));
        let lsb = (b - a).abs() / (codes.1 - codes.0) as f64;
        if (dac.volts_of(zero_code) - amp.zero_offset_v).abs() > lsb {
            return Err(Pa228Error::Setup {
                path: dac.raw().path().to_path_buf(),
                message: format!(
                    "zero_offset_v {} V is outside the DAC range [{}, {}] V (codes {}..={}); the DAC could not give zero current",
                    amp.zero_offset_v,
                    a.min(b),
                    a.max(b),
                    codes.0,
                    codes.1
                ),
            });
        }
        Ok(Drive {
            dac,
            gain: amp.gain,
            pol: amp.polarity.sign(),
            zero_v: amp.zero_offset_v,
            i_limit: amp.i_limit,
            zero_code,
        })
    }

    /// The code that gives zero current.
    pub fn zero_code(&self) -> i64 {
        self.zero_code
    }

    /// The DAC channel.
    pub fn dac(&self) -> &DacChannel {
        &self.dac
    }

    /// What code `code` applies.
    fn applied(&self, code: i64) -> DriveOut {
        let u = self.pol * (self.dac.volts_of(code) - self.zero_v);
        DriveOut {
            code,
            u,
            i: self.gain * u,
        }
    }

    /// The command for current `i` (A), clamped to the limit and the DAC range.
    pub fn for_current(&self, i: f64) -> DriveOut {
        let i = if i.is_nan() {
            0.0
        } else {
            i.clamp(-self.i_limit, self.i_limit)
        };
        let v = self.pol * i / self.gain + self.zero_v;
        let mut out = self.applied(self.dac.code_for(v));
        if out.i.abs() > self.i_limit {
            let step = (self.zero_code - out.code).signum();
            out = self.applied(out.code + step);
        }
        out
    }

    /// The command for `u` volts at the amplifier input (current `gain·u`).
    pub fn for_input_volts(&self, u: f64) -> DriveOut {
        self.for_current(self.gain * u)
    }

    /// The zero-current command.
    pub fn zero(&self) -> DriveOut {
        self.applied(self.zero_code)
    }

    /// Writes a code.
    pub fn write(&self, code: i64) -> Result<(), Pa228Error> {
        self.dac.write(code)
    }
}
