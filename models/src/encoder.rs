//! Incremental optical encoder with x4 quadrature decoding and an index channel.
//!
//! With `cpr` lines per revolution, x4 decoding gives `4·cpr` counts/rev and a quantum
//! `q = 2π / (4·cpr)` rad. The count is exactly `floor(θ / q)` in both directions, as an
//! up/down counter started at θ = 0 would show; [`QuadratureDecoder`] reproduces it from the
//! A/B channel levels.

use crate::params::{FieldError, Validate, finite};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Encoder parameters.
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EncoderParams {
    /// Lines (cycles) per revolution; x4 decoding gives 4·cpr counts/rev (paper: 500).
    pub cpr: u32,
    /// Angle of the index pulse, rad (default 0); the pulse is one count wide.
    #[serde(default)]
    pub index_angle: f64,
}

impl Default for EncoderParams {
    fn default() -> Self {
        EncoderParams {
            cpr: 500,
            index_angle: 0.0,
        }
    }
}

impl Validate for EncoderParams {
    fn validate(&self) -> Result<(), FieldError> {
        if self.cpr == 0 {
            return Err(FieldError::new(
                "cpr",
                "must be a positive number of lines per revolution, got 0",
            ));
        }
        finite("index_angle", self.index_angle, "angle in rad")
    }
}

/// An encoder: angle → counts.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoder {
    counts_per_rev: u32,
    q: f64,
    index_count: i64,
}

impl Encoder {
    /// Builds the encoder.
    pub fn new(p: &EncoderParams) -> Self {
        let counts_per_rev = 4 * p.cpr;
        let q = 2.0 * PI / counts_per_rev as f64;
        let index_count = (p.index_angle / q)
            .floor()
            .rem_euclid(counts_per_rev as f64) as i64;
        Encoder {
            counts_per_rev,
            q,
            index_count,
        }
    }

    /// Counts per revolution (4·cpr).
    pub fn counts_per_rev(&self) -> u32 {
        self.counts_per_rev
    }

    /// Quantum, rad per count.
    pub fn q(&self) -> f64 {
        self.q
    }

    /// Counter value for angle `theta` (rad): `floor(theta / q)`, exact in both directions.
    pub fn count(&self, theta: f64) -> i64 {
        (theta / self.q).floor() as i64
    }

    /// Angle of the lower edge of count `c`, rad (`c·q`).
    pub fn angle_of(&self, count: i64) -> f64 {
        count as f64 * self.q
    }

    /// Index channel level at angle `theta` (rad): high during one count per revolution.
    pub fn index(&self, theta: f64) -> bool {
        self.count(theta).rem_euclid(self.counts_per_rev as i64) == self.index_count
    }

    /// Channel levels (A, B) at angle `theta`: the quadrature Gray sequence 00, 10, 11, 01
    /// over four consecutive counts.
    pub fn channels(&self, theta: f64) -> (bool, bool) {
        match self.count(theta).rem_euclid(4) {
            0 => (false, false),
            1 => (true, false),
            2 => (true, true),
            _ => (false, true),
        }
    }

    /// Time of the last count edge crossed when the angle moved linearly from `theta0` at
    /// `t0` to `theta1` at `t1` (s); `None` when the count did not change.
    pub fn edge_time(&self, theta0: f64, t0: f64, theta1: f64, t1: f64) -> Option<f64> {
        let c0 = self.count(theta0);
        let c1 = self.count(theta1);
        if c0 == c1 || theta1 == theta0 {
            return None;
        }
        let edge = if c1 > c0 {
            self.angle_of(c1)
        } else {
            self.angle_of(c1 + 1)
        };
        let frac = ((edge - theta0) / (theta1 - theta0)).clamp(0.0, 1.0);
        Some(t0 + frac * (t1 - t0))
    }

    /// Value of an `bits`-wide hardware counter register holding `count` (wraps modulo 2^bits).
    pub fn register(count: i64, bits: u32) -> u64 {
        if bits >= 64 {
            count as u64
        } else {
            (count as u64) & ((1u64 << bits) - 1)
        }
    }

    /// Extends a wrapped `bits`-wide register reading to a full count, given the previous
    /// full count (valid while the count moves less than half the register range between reads).
    pub fn unwrap_register(prev: i64, reg: u64, bits: u32) -> i64 {
        if bits >= 64 {
            return reg as i64;
        }
        let m = 1i64 << bits;
        let delta = (reg as i64 - prev.rem_euclid(m)).rem_euclid(m);
        let delta = if delta >= m / 2 { delta - m } else { delta };
        prev + delta
    }
}

/// A hardware-style x4 quadrature decoder fed with A/B levels.
#[derive(Clone, Debug, Default)]
pub struct QuadratureDecoder {
    state: Option<u8>,
    count: i64,
}

impl QuadratureDecoder {
    /// A decoder whose counter starts at `count`.
    pub fn new(count: i64) -> Self {
        QuadratureDecoder { state: None, count }
    }

    /// Feeds the channel levels; returns the counter. A double step (both channels changed)
    /// is a missed edge and is ignored, as in hardware that flags an error.
    pub fn update(&mut self, a: bool, b: bool) -> i64 {
        // Gray position 0..3 for 00, 10, 11, 01.
        let pos = match (a, b) {
            (false, false) => 0u8,
            (true, false) => 1,
            (true, true) => 2,
            (false, true) => 3,
        };
        if let Some(prev) = self.state {
            match (pos + 4 - prev) % 4 {
                1 => self.count += 1,
                3 => self.count -= 1,
                _ => {}
            }
        }
        self.state = Some(pos);
        self.count
    }

    /// Current counter value.
    pub fn count(&self) -> i64 {
        self.count
    }
}
