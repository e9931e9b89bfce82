//! The hardware behind a fake tree: the rig plant of `hil_models` driven by the codes in the
//! DAC files, through amplifiers with hidden input offsets and polarities, writing its
//! encoder counts and current monitors into the counter and ADC files as the hardware would.
//! A test steps it in simulated time (as the [`Wait`] of a calibration) or on the wall clock
//! from a thread while a `hil` process drives the files.

use super::{ADC_SCALE, COUNT0, COUNT1, DAC_OFFSET, DAC_SCALE, DAC0, DAC1, Tree, repo};
use hil_drivers::pa228::{Pa228Error, Pa228Io, Wait};
use hil_models::rig::{Rig, RigInput, RigParams};

/// Current-sense ADC channels of the actuator and the load motor (`adc0`, `iio:device2`).
pub const ADC0: &str = "sys/bus/iio/devices/iio:device2/in_voltage0_raw";
/// Load-motor current sense.
pub const ADC1: &str = "sys/bus/iio/devices/iio:device2/in_voltage1_raw";
/// Current-sense monitor: 1 A/V around 1.65 V on a 12-bit 3.3 V ADC (0.8 mA per code).
pub const APV: f64 = 1.0;
/// Monitor output at zero current, V.
pub const MID_V: f64 = 1.65;
/// Hidden DAC output for zero current of each amplifier, V.
pub const HIDDEN_ZERO_V: [f64; 2] = [0.0237, -0.0151];

/// The rig behind the files.
pub struct FakeRig<'a> {
    /// The tree whose files it reads and writes.
    pub t: &'a Tree,
    /// The plant.
    pub rig: Rig,
    /// True DAC output for zero current, V.
    pub z: [f64; 2],
    /// True sign of the amplifier wiring.
    pub pol: [f64; 2],
    /// True sign of the counters (count = dir·floor(θ/q) + start).
    pub dir: [i64; 2],
    /// Raw counts at angle 0.
    pub start: [i64; 2],
    /// Values the counts run over (ceiling + 1).
    pub modulus: [i64; 2],
}

impl FakeRig<'_> {
    fn dac_volts(&self, rel: &str) -> f64 {
        let scale: f64 = DAC_SCALE.parse().unwrap();
        let offset: f64 = DAC_OFFSET.parse().unwrap();
        (self.t.int(rel) as f64 + offset) * scale * 1e-3
    }

    /// The true amplifier input of each motor for the codes in the DAC files, V.
    pub fn inputs(&self) -> [f64; 2] {
        [
            self.pol[0] * (self.dac_volts(DAC0) - self.z[0]),
            self.pol[1] * (self.dac_volts(DAC1) - self.z[1]),
        ]
    }

    /// Writes the counts and the current monitors as the hardware would show them (in
    /// place, so that a process reading them at the same time never sees an empty file).
    pub fn publish(&mut self) {
        let s = self.rig.sense();
        let scale: f64 = ADC_SCALE.parse().unwrap();
        for (k, (count, i)) in [(s.count1, s.i1), (s.count2, s.i2)].into_iter().enumerate() {
            let raw = (self.dir[k] * count + self.start[k]).rem_euclid(self.modulus[k]);
            self.t.poke([COUNT0, COUNT1][k], &format!("{raw}\n"));
            let code = ((i / APV + MID_V) * 1e3 / scale).round().clamp(0.0, 4095.0);
            self.t.poke([ADC0, ADC1][k], &format!("{code}\n"));
        }
    }

    /// Integrates the plant over `seconds` with the amplifier inputs the DAC files hold
    /// now, then publishes.
    pub fn step(&mut self, seconds: f64) {
        let [u1, u2] = self.inputs();
        self.rig.step(&RigInput { u1, u2 }, seconds);
        self.publish();
    }
}

impl Wait for FakeRig<'_> {
    fn wait(&mut self, _io: &mut Pa228Io, seconds: f64) -> Result<f64, Pa228Error> {
        self.step(seconds);
        Ok(seconds)
    }
}

/// The devices of the example configuration on `t` plus a current-sense ADC `adc0`, and
/// the rig at rest behind them: hidden offsets [`HIDDEN_ZERO_V`], the load amplifier
/// wired inverted, the actuator encoder counting backwards from 1950, the load encoder
/// forward from 100, the counts running over `modulus` values.
pub fn rig_at_rest(t: &Tree, modulus: [i64; 2]) -> FakeRig<'_> {
    super::hardware_example(t, "0");
    super::iio_adc(t, "iio:device2", "adc0", 2, "2048");
    let p = RigParams::load(&repo().join("params/rig_emulated_load.ron")).unwrap();
    let mut f = FakeRig {
        t,
        rig: Rig::new(&p, &repo().join("params")).unwrap(),
        z: HIDDEN_ZERO_V,
        pol: [1.0, -1.0],
        dir: [-1, 1],
        start: [1950, 100],
        modulus,
    };
    f.publish();
    f
}
