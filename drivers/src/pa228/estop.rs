//! The e-stop input: a GPIO `value` file or an IIO voltage channel against a threshold.
//! Once seen active it stays latched for the life of the I/O object (until `hil run` is
//! restarted), whatever the input does afterwards.

use super::config::{DeviceSpec, EStopConfig, Level};
use super::error::Pa228Error;
use super::gpio::GpioInput;
use super::iio::AdcChannel;
use super::sysfs::{Bus, find_device, under_root};
use std::path::{Path, PathBuf};

enum Input {
    Gpio(GpioInput),
    Iio { adc: AdcChannel, threshold_v: f64 },
}

/// The e-stop input and its latch.
pub struct EStop {
    input: Input,
    active: Level,
    latched: bool,
    /// What the input is, for messages.
    label: String,
}

impl EStop {
    /// Opens the input described by `cfg` under `root` and reads it once (an e-stop already
    /// pressed at open latches at once).
    pub fn open(cfg: &EStopConfig, root: &Path) -> Result<EStop, Pa228Error> {
        let (input, active, label) = match cfg {
            EStopConfig::Gpio { path, active } => {
                let p = under_root(root, path);
                (
                    Input::Gpio(GpioInput::open(&p)?),
                    *active,
                    p.display().to_string(),
                )
            }
            EStopConfig::Iio {
                device,
                channel,
                threshold_v,
                active,
            } => {
                let dev = find_device(root, Bus::Iio, device)?;
                let adc = AdcChannel::open(&dev, *channel)?;
                let label = iio_label(&dev, device, *channel);
                (
                    Input::Iio {
                        adc,
                        threshold_v: *threshold_v,
                    },
                    *active,
                    label,
                )
            }
        };
        let mut e = EStop {
            input,
            active,
            latched: false,
            label,
        };
        e.poll()?;
        Ok(e)
    }

    /// Reads the input; returns true when the e-stop is latched (now or before).
    pub fn poll(&mut self) -> Result<bool, Pa228Error> {
        let high = match &self.input {
            Input::Gpio(g) => g.read()?,
            Input::Iio { adc, threshold_v } => adc.read_volts()? >= *threshold_v,
        };
        let pressed = high == (self.active == Level::High);
        if pressed && !self.latched {
            self.latched = true;
            eprintln!(
                "e-stop: {} is active; the PA228 outputs stay at zero current until `hil run` is restarted",
                self.label
            );
        }
        Ok(self.latched)
    }

    /// True once the e-stop has been seen active.
    pub fn latched(&self) -> bool {
        self.latched
    }

    /// What the input is, for messages: its value file (and device).
    pub fn label(&self) -> &str {
        &self.label
    }
}

fn iio_label(dev: &Path, spec: &DeviceSpec, ch: u32) -> String {
    let raw: PathBuf = super::iio::channel_attr(dev, super::iio::Dir::In, ch, "raw");
    format!("{} ({spec})", raw.display())
}
