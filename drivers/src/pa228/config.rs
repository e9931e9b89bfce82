//! The RON configuration of a PA228 rig: which DAC channel drives each amplifier, which
//! counter reads each encoder, the amplifier gains, polarities, zero offsets and current
//! limits, optional ADC current-sense channels, the e-stop input and the plausibility limit
//! of the count-jump check. `params/pa228_hardware.ron` is the example.
//!
//! Conventions: the *actuator* is driven by `u1`, volts at its amplifier input; the *load
//! motor* by `i2`, amps. A command `u` (V at the amplifier input, before the offset) becomes
//! the DAC output `v = polarity·u + zero_offset_v` (V); the DAC code is
//! `round(1000·v/scale − offset)` with the IIO `scale` (mV per code) and `offset` (codes).
//! Positive current turns the shaft in the positive angle direction once calibrated.

use hil_config::{FieldError, ParamError, Validate, finite, fmt_num, positive};
use hil_models::estimate::EstimatorSpec;
use hil_models::{Encoder, EncoderParams};
use serde::Deserialize;
use std::path::Path;

/// A device: by its `name` attribute, or by its folder (both under the device root).
#[derive(Deserialize, Clone, Debug, PartialEq, Eq)]
pub enum DeviceSpec {
    /// The device whose `name` attribute is this (e.g. `Name("dac0")`).
    Name(String),
    /// The device folder, e.g. `Path("/sys/bus/iio/devices/iio:device3")`.
    Path(String),
}

impl std::fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DeviceSpec::Name(n) => write!(f, "device named `{n}`"),
            DeviceSpec::Path(p) => write!(f, "device at `{p}`"),
        }
    }
}

/// Sign of the amplifier input relative to the command.
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Polarity {
    /// DAC volts = +u (+ offset).
    Normal,
    /// DAC volts = −u (+ offset): the amplifier input is wired the other way round.
    Inverted,
}

impl Polarity {
    /// +1 or −1.
    pub fn sign(self) -> f64 {
        match self {
            Polarity::Normal => 1.0,
            Polarity::Inverted => -1.0,
        }
    }

    /// The other polarity.
    pub fn flipped(self) -> Polarity {
        match self {
            Polarity::Normal => Polarity::Inverted,
            Polarity::Inverted => Polarity::Normal,
        }
    }
}

/// Sign of the angle relative to the counter.
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Angle = +count·q.
    Forward,
    /// Angle = −count·q.
    Reversed,
}

impl Direction {
    /// +1 or −1.
    pub fn sign(self) -> i64 {
        match self {
            Direction::Forward => 1,
            Direction::Reversed => -1,
        }
    }
}

/// Logic level.
#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    /// High (GPIO value 1, IIO channel at or above the threshold).
    High,
    /// Low (GPIO value 0, IIO channel below the threshold).
    Low,
}

/// A DAC output channel (Linux IIO `out_voltageN_raw`).
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DacConfig {
    /// The IIO DAC device.
    pub device: DeviceSpec,
    /// Channel number N of `out_voltageN_raw`.
    pub channel: u32,
    /// Valid raw codes `(lowest, highest)` of the DAC (e.g. `(0, 65535)` for 16 bits).
    pub codes: (i64, i64),
}

/// The PA228 amplifier of one motor (transconductance: input volts → output amps).
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AmplifierConfig {
    /// Transconductance, A/V (> 0).
    pub gain: f64,
    /// Sign of the wiring between DAC and amplifier input.
    pub polarity: Polarity,
    /// DAC output that gives zero current, V (the amplifier's input offset; measured by
    /// calibration).
    pub zero_offset_v: f64,
    /// Current limit, A (> 0): every command is clamped to ±this.
    pub i_limit: f64,
    /// Motor torque constant, N·m/A, for the `torque` signals (omitted: they are NaN).
    #[serde(default)]
    pub kt: Option<f64>,
}

/// The encoder counter of one motor (Linux counter `countN`).
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    /// The counter device.
    pub device: DeviceSpec,
    /// Count number N of `countN`.
    pub count: u32,
    /// Encoder lines per revolution (x4 decoding: 4·cpr counts per revolution).
    pub cpr: u32,
    /// Sign of the angle (measured by calibration).
    pub direction: Direction,
    /// Ceiling to write at start (the count wraps from it to 0); omitted: the device's.
    #[serde(default)]
    pub ceiling: Option<u64>,
    /// Signal number Z of the index channel (`signalZ/signal` is sampled), if wired.
    #[serde(default)]
    pub index_signal: Option<u32>,
}

/// An ADC channel that reads the amplifier's current monitor (IIO `in_voltageN_raw`).
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CurrentSenseConfig {
    /// The IIO ADC device.
    pub device: DeviceSpec,
    /// Channel number N of `in_voltageN_raw`.
    pub channel: u32,
    /// Current per volt of the monitor output, A/V (non-zero; negative when it reads
    /// the other way).
    pub amps_per_volt: f64,
    /// Monitor output at zero current, V.
    #[serde(default)]
    pub offset_v: f64,
}

/// One motor: its DAC channel, amplifier, encoder and optional current sense.
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AxisConfig {
    /// The DAC channel at the amplifier input.
    pub dac: DacConfig,
    /// The amplifier.
    pub amplifier: AmplifierConfig,
    /// The encoder counter.
    pub encoder: EncoderConfig,
    /// The current-sense ADC channel; omitted: the published current is the commanded one.
    #[serde(default)]
    pub current_sense: Option<CurrentSenseConfig>,
}

/// The e-stop input: while active, and latched until restart, every output is at zero.
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub enum EStopConfig {
    /// A GPIO `value` file (e.g. `/sys/class/gpio/gpio17/value`), active at `active`.
    Gpio {
        /// Path of the `value` file (under the device root).
        path: String,
        /// Level at which the e-stop is pressed.
        active: Level,
    },
    /// An IIO input channel compared with a threshold.
    Iio {
        /// The IIO ADC device.
        device: DeviceSpec,
        /// Channel number N of `in_voltageN_raw`.
        channel: u32,
        /// Threshold, V: at or above it the input is high.
        threshold_v: f64,
        /// Level at which the e-stop is pressed.
        active: Level,
    },
}

/// The configuration of a PA228 rig (the actuator and the load motor).
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Pa228Config {
    /// The actuator (command `u1`, V at its amplifier input).
    pub actuator: AxisConfig,
    /// The load motor (command `i2`, A).
    pub load_motor: AxisConfig,
    /// Largest physically possible shaft speed, rad/s: a count change beyond it within one
    /// sample is a fault.
    pub max_speed: f64,
    /// The speed estimator (default `FilteredDifference(cutoff_hz: 100)`); `Observer` is not
    /// available (this layer does not know the shaft inertia).
    #[serde(default)]
    pub estimator: EstimatorSpec,
    /// Dead-man time, s: without a new command for this long the outputs go to zero.
    pub watchdog: f64,
    /// The e-stop input, if wired.
    #[serde(default)]
    pub estop: Option<EStopConfig>,
}

impl Pa228Config {
    /// Reads and validates a configuration file; errors name `file:line:column`.
    pub fn load(path: &Path) -> Result<Pa228Config, ParamError> {
        hil_config::load_validated(path)
    }

    /// Parses and validates configuration text (`path` names it in errors).
    pub fn parse(src: &str, path: &Path) -> Result<Pa228Config, ParamError> {
        hil_config::parse_validated(src, path)
    }

    /// The two axes with their names: `[("actuator", ..), ("load_motor", ..)]`.
    pub fn axes(&self) -> [(&'static str, &AxisConfig); 2] {
        [
            ("actuator", &self.actuator),
            ("load_motor", &self.load_motor),
        ]
    }
}

impl Validate for DacConfig {
    fn validate(&self) -> Result<(), FieldError> {
        let (lo, hi) = self.codes;
        if lo >= hi {
            return Err(FieldError::new(
                "codes",
                format!(
                    "must be (lowest, highest) raw codes with lowest < highest, got ({lo}, {hi})"
                ),
            ));
        }
        Ok(())
    }
}

impl Validate for AmplifierConfig {
    fn validate(&self) -> Result<(), FieldError> {
        positive("gain", self.gain, "transconductance in A/V")?;
        finite("zero_offset_v", self.zero_offset_v, "voltage in V")?;
        positive("i_limit", self.i_limit, "current limit in A")?;
        if let Some(kt) = self.kt {
            positive("kt", kt, "torque constant in N·m/A")?;
        }
        Ok(())
    }
}

impl EncoderConfig {
    /// The encoder of `hil_models` with these lines (counts per revolution, rad per count).
    pub fn encoder(&self) -> Encoder {
        Encoder::new(&self.params())
    }

    fn params(&self) -> EncoderParams {
        EncoderParams {
            cpr: self.cpr,
            index_angle: 0.0,
        }
    }
}

impl Validate for EncoderConfig {
    fn validate(&self) -> Result<(), FieldError> {
        self.params().validate()?;
        if self.ceiling == Some(0) {
            return Err(FieldError::new(
                "ceiling",
                "must be at least 1 (the count runs 0..=ceiling), got 0",
            ));
        }
        Ok(())
    }
}

impl Validate for CurrentSenseConfig {
    fn validate(&self) -> Result<(), FieldError> {
        if !(self.amps_per_volt.is_finite() && self.amps_per_volt != 0.0) {
            return Err(FieldError::new(
                "amps_per_volt",
                format!(
                    "must be a non-zero current per volt in A/V, got {}",
                    fmt_num(self.amps_per_volt)
                ),
            ));
        }
        finite("offset_v", self.offset_v, "voltage in V")
    }
}

impl Validate for AxisConfig {
    fn validate(&self) -> Result<(), FieldError> {
        self.dac.validate().map_err(|e| e.within("dac"))?;
        self.amplifier
            .validate()
            .map_err(|e| e.within("amplifier"))?;
        self.encoder.validate().map_err(|e| e.within("encoder"))?;
        if let Some(s) = &self.current_sense {
            s.validate().map_err(|e| e.within("current_sense"))?;
        }
        Ok(())
    }
}

impl Validate for Pa228Config {
    fn validate(&self) -> Result<(), FieldError> {
        for (name, axis) in self.axes() {
            axis.validate().map_err(|e| e.within(name))?;
        }
        let (a, l) = (&self.actuator, &self.load_motor);
        not_shared(
            "load_motor.dac.channel",
            (&a.dac.device, a.dac.channel),
            (&l.dac.device, l.dac.channel),
            &format!("channel {}", l.dac.channel),
        )?;
        not_shared(
            "load_motor.encoder.count",
            (&a.encoder.device, a.encoder.count),
            (&l.encoder.device, l.encoder.count),
            &format!("count{}", l.encoder.count),
        )?;
        positive("max_speed", self.max_speed, "speed in rad/s")?;
        positive("watchdog", self.watchdog, "time in s")?;
        if matches!(self.estimator, EstimatorSpec::Observer { .. }) {
            return Err(FieldError::new(
                "estimator",
                "cannot be `Observer` here (the hardware layer does not know the shaft inertia); use FilteredDifference, LeastSquares, TrackingLoop or Period",
            ));
        }
        if let Some(EStopConfig::Iio { threshold_v, .. }) = &self.estop {
            finite("estop.threshold_v", *threshold_v, "voltage in V")?;
        }
        Ok(())
    }
}

/// An error at `field` when the load motor uses the actuator's (device, number), named
/// `what` (`channel 0`, `count0`).
fn not_shared(
    field: &str,
    actuator: (&DeviceSpec, u32),
    load: (&DeviceSpec, u32),
    what: &str,
) -> Result<(), FieldError> {
    if actuator != load {
        return Ok(());
    }
    Err(FieldError::new(
        field,
        format!(
            "is {what} of the {}, which the actuator uses already; give each motor its own",
            load.0
        ),
    ))
}
