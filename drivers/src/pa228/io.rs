//! The I/O object of a PA228 rig: two DAC channels into the amplifiers, two encoder
//! counters, optional current-sense ADC channels and an optional e-stop input.
//!
//! Safety, in order of the life of the object:
//! - [`Pa228Io::open`] writes the zero-current code to each DAC channel as soon as it is
//!   opened, before anything else is set up, and again on any set-up error;
//! - every command is clamped to the current limit and the DAC range;
//! - a read or write error, an unreadable value or a count jump larger than `max_speed`
//!   allows is a fault: zero is written, the error is returned, and from then on only zero
//!   is written ([`Pa228Error::Stopped`]);
//! - an e-stop seen active latches zero for the life of the object;
//! - SIGINT/SIGTERM and a panic in any thread latch zero (see [`safety`](super::safety)),
//!   and the dead-man thread writes zero when commands stop for `watchdog` s;
//! - [`Pa228Io::zero`] (the node's safe state) and `Drop` write zero.

use super::config::{AxisConfig, Pa228Config};
use super::counter::CounterChannel;
use super::drive::{Drive, DriveOut};
use super::error::Pa228Error;
use super::estop::EStop;
use super::frame::{Applied, AxisSample, Sample, sensor_frame};
use super::iio::{AdcChannel, DacChannel};
use super::safety::{LatchReason, SafetyNet, ZeroWriter};
use super::sysfs::{Bus, find_device};
use hil_config::Validate;
use hil_models::estimate::{Estimator, Measurement, ObserverPlant};
use std::path::Path;

/// Names of the axes in messages.
const AXES: [&str; 2] = ["actuator", "load motor"];

/// A current-sense channel: amps = (volts − offset_v)·amps_per_volt.
struct Sense {
    adc: AdcChannel,
    amps_per_volt: f64,
    offset_v: f64,
}

impl Sense {
    fn read(&self) -> Result<f64, Pa228Error> {
        Ok((self.adc.read_volts()? - self.offset_v) * self.amps_per_volt)
    }
}

/// The encoder side of one axis.
struct Axis {
    counter: CounterChannel,
    sense: Option<Sense>,
    estimator: Estimator,
    /// rad per count.
    q: f64,
    direction: i64,
    kt: Option<f64>,
    last_count: i64,
    edge_time: f64,
}

/// The hardware of a PA228 rig, open. See the module documentation for its safety.
pub struct Pa228Io {
    drives: [Drive; 2],
    axes: [Axis; 2],
    estop: Option<EStop>,
    net: SafetyNet,
    dt: f64,
    max_speed: f64,
    fault: Option<String>,
    last_t: Option<f64>,
    sample: Sample,
    applied: Applied,
}

impl std::fmt::Debug for Pa228Io {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pa228Io")
            .field("sample", &self.sample)
            .field("applied", &self.applied)
            .field("fault", &self.fault)
            .finish_non_exhaustive()
    }
}

/// Opens the DAC channel of `axis` and writes its zero code at once.
fn open_drive(axis: &AxisConfig, root: &Path) -> Result<Drive, Pa228Error> {
    let dev = find_device(root, Bus::Iio, &axis.dac.device)?;
    let dac = DacChannel::open(&dev, axis.dac.channel, axis.dac.codes)?;
    let drive = Drive::new(dac, &axis.amplifier, axis.dac.codes)?;
    drive.write(drive.zero_code())?;
    drive.dac().power_up()?;
    Ok(drive)
}

/// Opens the encoder (and current sense) of `axis`.
fn open_axis(
    cfg: &Pa228Config,
    axis: &AxisConfig,
    root: &Path,
    dt: f64,
) -> Result<Axis, Pa228Error> {
    let e = &axis.encoder;
    let dev = find_device(root, Bus::Counter, &e.device)?;
    let counter = CounterChannel::open(&dev, e.count, e.ceiling, e.index_signal)?;
    let q = e.encoder().q();
    let ceiling = counter.path().with_file_name("ceiling");
    if let Some(err) = ceiling_problem(&ceiling, counter.modulus(), q, cfg.max_speed, dt) {
        return Err(err);
    }
    let sense = match &axis.current_sense {
        Some(s) => {
            let dev = find_device(root, Bus::Iio, &s.device)?;
            let sense = Sense {
                adc: AdcChannel::open(&dev, s.channel)?,
                amps_per_volt: s.amps_per_volt,
                offset_v: s.offset_v,
            };
            sense.read()?;
            Some(sense)
        }
        None => None,
    };
    Ok(Axis {
        counter,
        sense,
        estimator: cfg.estimator.build(dt, q, ObserverPlant::default()),
        q,
        direction: e.direction.sign(),
        kt: axis.amplifier.kt,
        last_count: 0,
        edge_time: 0.0,
    })
}

/// The error when a count running over `modulus` values cannot tell the direction of the
/// largest change per sample (`max_speed` rad/s over `dt` s, `q` rad per count); `path` is
/// the `ceiling` file named in it.
pub(crate) fn ceiling_problem(
    path: &Path,
    modulus: u128,
    q: f64,
    max_speed: f64,
    dt: f64,
) -> Option<Pa228Error> {
    let per_cycle = max_counts(max_speed, dt, q);
    (2 * per_cycle as u128 >= modulus).then(|| Pa228Error::Setup {
        path: path.to_path_buf(),
        message: format!(
            "the count wraps every {modulus} counts, too few to tell the direction of up to {per_cycle} counts per sample (max_speed {max_speed} rad/s at {} Hz); set a larger `ceiling`",
            1.0 / dt
        ),
    })
}

/// Largest count change possible in `interval` s at `max_speed` rad/s, plus one count for
/// the quantisation.
fn max_counts(max_speed: f64, interval: f64, q: f64) -> u64 {
    (max_speed * interval / q).ceil() as u64 + 1
}

impl Pa228Io {
    /// Opens the rig described by `cfg` with every device path under `device_root` (`/`
    /// on a real PC), for samples every `dt` s. Writes zero current first; every error
    /// names the file concerned.
    pub fn open(cfg: &Pa228Config, device_root: &Path, dt: f64) -> Result<Pa228Io, Pa228Error> {
        cfg.validate()
            .map_err(|e| Pa228Error::Config(e.to_string()))?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Pa228Error::Config(format!(
                "the sample period must be a positive time in s, got {dt}"
            )));
        }
        cfg.estimator
            .validate(dt)
            .map_err(|e| Pa228Error::Config(format!("field `estimator`: {e}")))?;
        let d1 = open_drive(&cfg.actuator, device_root)?;
        let d2 = match open_drive(&cfg.load_motor, device_root) {
            Ok(d) => d,
            Err(e) => {
                let _ = d1.write(d1.zero_code());
                return Err(e);
            }
        };
        let drives = [d1, d2];
        let writer = ZeroWriter::new(
            &drives
                .iter()
                .map(|d| (d.dac().raw().file(), d.zero_code()))
                .collect::<Vec<_>>(),
        )
        .map_err(|e| Pa228Error::io(drives[0].dac().raw().path(), "duplicate", e))?;
        let net = SafetyNet::install(writer, cfg.watchdog)
            .map_err(|e| Pa228Error::Config(format!("cannot install the safety net: {e}")))?;
        let rest = (|| {
            let axes = [
                open_axis(cfg, &cfg.actuator, device_root, dt)?,
                open_axis(cfg, &cfg.load_motor, device_root, dt)?,
            ];
            let estop = cfg
                .estop
                .as_ref()
                .map(|e| EStop::open(e, device_root))
                .transpose()?;
            Ok((axes, estop))
        })();
        let (axes, estop) = match rest {
            Ok(r) => r,
            Err(e) => {
                net.writer().zero();
                return Err(e);
            }
        };
        let mut io = Pa228Io {
            applied: Applied {
                actuator: drives[0].zero(),
                load_motor: drives[1].zero(),
                zeroed: true,
            },
            drives,
            axes,
            estop,
            net,
            dt,
            max_speed: cfg.max_speed,
            fault: None,
            last_t: None,
            sample: Sample::default(),
        };
        io.sample.estop = io.estop.as_ref().is_some_and(EStop::latched);
        Ok(io)
    }

    /// Samples the encoders, the current senses and the e-stop at time `t` (s, the cycle
    /// time: the count-jump check allows `max_speed` over the time since the previous
    /// sample, at least `dt`). A count jump, a read error or garbage in a value file is a
    /// fault: zero is written and the error returned.
    pub fn sample(&mut self, t: f64) -> Result<Sample, Pa228Error> {
        if let Some(f) = &self.fault {
            return Err(Pa228Error::Stopped(f.clone()));
        }
        match self.read(t) {
            Ok(s) => {
                self.sample = s;
                if s.estop {
                    self.write_zero()?;
                }
                Ok(s)
            }
            Err(e) => Err(self.fail(e)),
        }
    }

    fn read(&mut self, t: f64) -> Result<Sample, Pa228Error> {
        // The time since the previous sample on the caller's clock (the cycle time, which
        // in realtime runs skips the cycles a stalled driver missed), at least one period.
        let interval = self.last_t.map_or(self.dt, |p| (t - p).max(self.dt));
        self.last_t = Some(t);
        let mut out = [AxisSample::default(); 2];
        for (k, a) in self.axes.iter_mut().enumerate() {
            a.counter
                .read_delta(max_counts(self.max_speed, interval, a.q), AXES[k], interval)?;
            let count = (a.direction as i128 * a.counter.position()) as i64;
            if count != a.last_count {
                a.last_count = count;
                a.edge_time = t;
            }
            let theta = count as f64 * a.q;
            let est = a.estimator.update(&Measurement {
                t,
                theta,
                edge_time: a.edge_time,
                torque: 0.0,
            });
            out[k] = AxisSample {
                count,
                theta,
                omega: est.omega,
                alpha: est.alpha,
                current: a.sense.as_ref().map(Sense::read).transpose()?,
                edge_time: a.edge_time,
                index: a.counter.index()?,
            };
        }
        let estop = match &mut self.estop {
            Some(e) => e.poll()?,
            None => false,
        };
        Ok(Sample {
            t,
            actuator: out[0],
            load_motor: out[1],
            estop,
        })
    }

    /// Applies `u1` (V at the actuator amplifier input) and `i2` (A for the load motor),
    /// each clamped to its current limit and the DAC range; returns what was applied.
    /// Latched (e-stop, signal, panic): writes zero and says so in [`Applied::zeroed`].
    pub fn actuate(&mut self, u1: f64, i2: f64) -> Result<Applied, Pa228Error> {
        if let Some(f) = &self.fault {
            self.net.writer().zero();
            return Err(Pa228Error::Stopped(f.clone()));
        }
        if self.latched() {
            self.write_zero()?;
            return Ok(self.applied);
        }
        let a = self.drives[0].for_input_volts(u1);
        let b = self.drives[1].for_current(i2);
        if let Err(e) = self.write_codes(a, b) {
            return Err(self.fail(e));
        }
        // A signal or panic between the check above and the writes: zero again.
        if self.latched() {
            self.write_zero()?;
            return Ok(self.applied);
        }
        Ok(self.applied)
    }

    fn write_codes(&mut self, a: DriveOut, b: DriveOut) -> Result<(), Pa228Error> {
        self.drives[0].write(a.code)?;
        self.drives[1].write(b.code)?;
        let armed = a.code != self.drives[0].zero_code() || b.code != self.drives[1].zero_code();
        self.net.feed(armed);
        self.applied = Applied {
            actuator: a,
            load_motor: b,
            zeroed: false,
        };
        Ok(())
    }

    fn write_zero(&mut self) -> Result<(), Pa228Error> {
        let (a, b) = (self.drives[0].zero(), self.drives[1].zero());
        let r = self.write_codes(a, b);
        self.applied.zeroed = true;
        r.inspect_err(|_| self.net.writer().zero())
    }

    /// Writes zero current to both amplifiers (the node's safe state). Does not latch: the
    /// next [`actuate`](Pa228Io::actuate) drives again.
    pub fn zero(&mut self) -> Result<(), Pa228Error> {
        self.write_zero()
    }

    /// Records a fault: zero through the safety writer, latch, return the error.
    fn fail(&mut self, e: Pa228Error) -> Pa228Error {
        self.net.writer().zero();
        self.applied = Applied {
            actuator: self.drives[0].zero(),
            load_motor: self.drives[1].zero(),
            zeroed: true,
        };
        self.fault.get_or_insert_with(|| e.to_string());
        e
    }

    fn latched(&self) -> bool {
        self.sample.estop || self.net.writer().latched().is_some()
    }

    /// The last sample.
    pub fn last_sample(&self) -> &Sample {
        &self.sample
    }

    /// The last actuation.
    pub fn last_applied(&self) -> &Applied {
        &self.applied
    }

    /// The `sensors` frame of the last sample (see [`frame`](super::frame) for what stands
    /// in for the signals a real rig cannot measure).
    pub fn sensor_frame(&self) -> crate::rig_ports::Sensors {
        sensor_frame(
            &self.sample,
            &self.applied,
            [self.axes[0].kt, self.axes[1].kt],
        )
    }

    /// True once SIGINT or SIGTERM has arrived: the outputs are latched at zero and the
    /// owner should stop.
    pub fn stop_requested(&self) -> bool {
        self.net.writer().latched() == Some(LatchReason::Signal)
    }

    /// True once the e-stop has been seen active.
    pub fn estop_latched(&self) -> bool {
        self.sample.estop
    }

    /// The e-stop input (its value file, for messages), if one is configured.
    pub fn estop_input(&self) -> Option<&str> {
        self.estop.as_ref().map(EStop::label)
    }

    /// The fault that stopped the outputs, if any.
    pub fn fault(&self) -> Option<&str> {
        self.fault.as_deref()
    }

    /// The zero-current DAC codes `[actuator, load motor]`.
    pub fn zero_codes(&self) -> [i64; 2] {
        [self.drives[0].zero_code(), self.drives[1].zero_code()]
    }

    /// The sample period given at open, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }
}

impl Drop for Pa228Io {
    fn drop(&mut self) {
        for d in &self.drives {
            let _ = d.write(d.zero_code());
        }
        self.net.writer().zero();
    }
}
