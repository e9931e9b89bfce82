//! Power amplifier (the paper's PA228).
//!
//! * **Transconductance** mode: the command is `i_cmd = clamp(gain·u, ±i_limit)` (A); the
//!   current loop is first order, `di/dt = 2π·bandwidth_hz·(i_cmd − i)`, and the supply
//!   compliance limits the rate: the voltage needed, `L di/dt + R i + Ke ω`, must stay within
//!   ±`supply_v` (also ±`u_max` of the motor), so di/dt is clamped to
//!   `[(−V − R i − Ke ω)/L, (V − R i − Ke ω)/L]`.
//! * **Voltage** mode: the motor terminal voltage is `U = clamp(gain·u, ±supply_v)` (V),
//!   applied instantly (the voltage loop is assumed much faster than the electrical pole);
//!   the motor's eq. 4 then sets the current. The current is clamped to ±`i_limit`.

use crate::params::{FieldError, Validate, positive};
use serde::{Deserialize, Serialize};

/// Operating mode of the amplifier.
#[derive(Deserialize, Serialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum AmplifierMode {
    /// Input volts → output amps (gain in A/V).
    Transconductance,
    /// Input volts → output volts (gain in V/V).
    Voltage,
}

/// Parameters of the power amplifier; SI units.
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AmplifierParams {
    /// Operating mode.
    pub mode: AmplifierMode,
    /// Gain: A/V in transconductance mode, V/V in voltage mode (> 0).
    pub gain: f64,
    /// Current-loop bandwidth (−3 dB of the first-order loop), Hz (> 0). Unused in voltage mode.
    pub bandwidth_hz: f64,
    /// Supply (compliance) voltage, V (> 0).
    pub supply_v: f64,
    /// Output current limit, A (> 0).
    pub i_limit: f64,
}

impl AmplifierParams {
    /// Priors for the PA228 in transconductance mode (assumed values, see `params/pa228.ron`).
    pub fn pa228() -> Self {
        AmplifierParams {
            mode: AmplifierMode::Transconductance,
            gain: 1.0,
            bandwidth_hz: 2000.0,
            supply_v: 24.0,
            i_limit: 5.0,
        }
    }

    /// A voltage-mode amplifier with the given gain (V/V) and supply (V), for eq. 6 studies.
    pub fn voltage(gain: f64, supply_v: f64) -> Self {
        AmplifierParams {
            mode: AmplifierMode::Voltage,
            gain,
            bandwidth_hz: 1.0e4,
            supply_v,
            i_limit: 1.0e3,
        }
    }

    /// Current-loop bandwidth as an angular frequency, rad/s.
    pub fn omega_c(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.bandwidth_hz
    }

    /// Current command for input `u` (V), clamped to ±`i_limit` and ±`i_max`, A.
    pub fn current_command(&self, u: f64, i_max: f64) -> f64 {
        let lim = self.i_limit.min(i_max);
        (self.gain * u).clamp(-lim, lim)
    }

    /// Output voltage for input `u` (V) in voltage mode, clamped to ±min(`supply_v`, `u_max`), V.
    pub fn voltage_command(&self, u: f64, u_max: f64) -> f64 {
        let lim = self.supply_v.min(u_max);
        (self.gain * u).clamp(-lim, lim)
    }
}

impl Validate for AmplifierParams {
    fn validate(&self) -> Result<(), FieldError> {
        positive("gain", self.gain, "gain in A/V (or V/V in voltage mode)")?;
        positive("bandwidth_hz", self.bandwidth_hz, "bandwidth in Hz")?;
        positive("supply_v", self.supply_v, "supply voltage in V")?;
        positive("i_limit", self.i_limit, "current limit in A")?;
        Ok(())
    }
}
