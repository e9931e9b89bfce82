//! Calibration of a PA228 rig: the DAC offset that gives zero current, and the signs
//! (encoder directions, load-motor polarity) that make positive current turn the shaft in
//! the positive angle direction.
//!
//! 1. **Zero offset** (each motor with a current sense): commands of −δ, 0 and +δ A
//!    (`probe_current`, small enough that the motor does not break away), each held
//!    `settle` s and then averaged over `samples` samples; a least-squares line
//!    `i = a + b·u` through the measured currents gives the input `u₀ = −a/b` of zero
//!    current, and the new offset is `polarity·u₀ + zero_offset_v` (V at the DAC). `b` is
//!    the measured transconductance; a slope far from the configured gain is an error.
//! 2. **Directions**: the actuator is pushed with `push_current` for `push_time` s, then
//!    rests at zero for `rest` s. Positive current defines the positive direction: each
//!    encoder's direction is set so that its count went up (both encoders are on the one
//!    shaft). Then the load motor is pushed the same way: if the shaft turned the other way,
//!    the load motor's polarity is flipped.
//!
//! The procedure runs on a [`Pa228Io`] and a [`Wait`] that lets time pass between samples
//! (the wall clock on hardware; a test can advance a simulated plant instead).
//! [`write_back`] edits the values in the RON file in place, keeping its comments.

use super::config::{Direction, Pa228Config, Polarity};
use super::error::Pa228Error;
use super::frame::Sample;
use super::io::Pa228Io;
use hil_config::{ParamError, line_col, locate};
use std::path::Path;

/// Lets time pass during calibration.
pub trait Wait {
    /// Returns after at least `seconds` s with the last command held, and the time that
    /// passed since the previous call returned, s (at least `seconds`): the count-jump check
    /// of the next sample allows for the whole of it, so a process held back by a busy
    /// machine is not mistaken for an encoder fault.
    fn wait(&mut self, io: &mut Pa228Io, seconds: f64) -> Result<f64, Pa228Error>;
}

/// Waits on the wall clock (real hardware).
#[derive(Debug, Clone, Copy, Default)]
pub struct WallClock {
    last: Option<std::time::Instant>,
}

impl Wait for WallClock {
    fn wait(&mut self, _io: &mut Pa228Io, seconds: f64) -> Result<f64, Pa228Error> {
        let seconds = seconds.max(0.0);
        std::thread::sleep(std::time::Duration::from_secs_f64(seconds));
        let now = std::time::Instant::now();
        let passed = self
            .last
            .map_or(seconds, |l| (now - l).as_secs_f64().max(seconds));
        self.last = Some(now);
        Ok(passed)
    }
}

/// The settings of the procedure (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationPlan {
    /// Probe current δ of the zero-offset fit, A.
    pub probe_current: f64,
    /// Time to settle after each change of command, s.
    pub settle: f64,
    /// Samples averaged per probe.
    pub samples: usize,
    /// Current of the direction pushes, A.
    pub push_current: f64,
    /// Duration of each push, s.
    pub push_time: f64,
    /// Time at zero after each push, s.
    pub rest: f64,
    /// Smallest movement of a push that counts as a turn, counts.
    pub min_counts: i64,
}

impl Default for CalibrationPlan {
    /// δ = 0.05 A, 20 ms settle, 50 samples, 0.3 A pushes of 50 ms, 0.3 s rest, 10 counts.
    fn default() -> Self {
        CalibrationPlan {
            probe_current: 0.05,
            settle: 0.02,
            samples: 50,
            push_current: 0.3,
            push_time: 0.05,
            rest: 0.3,
            min_counts: 10,
        }
    }
}

/// What calibration measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// New `zero_offset_v` per motor `[actuator, load motor]`, V (`None`: no current sense).
    pub zero_offset_v: [Option<f64>; 2],
    /// Measured transconductance per motor, A/V (`None`: no current sense).
    pub measured_gain: [Option<f64>; 2],
    /// Encoder directions.
    pub direction: [Direction; 2],
    /// Load-motor polarity.
    pub load_polarity: Polarity,
    /// Counts moved by the actuator push, `[actuator encoder, load encoder]` (raw counter).
    pub push_counts: [i64; 2],
}

impl Calibration {
    /// `cfg` with the measured values in place.
    pub fn apply(&self, cfg: &Pa228Config) -> Pa228Config {
        let mut c = cfg.clone();
        for (k, axis) in [&mut c.actuator, &mut c.load_motor].into_iter().enumerate() {
            if let Some(z) = self.zero_offset_v[k] {
                axis.amplifier.zero_offset_v = z;
            }
            axis.encoder.direction = self.direction[k];
        }
        c.load_motor.amplifier.polarity = self.load_polarity;
        c
    }

    /// The `(field path, RON value)` edits that [`write_back`] makes.
    pub fn edits(&self) -> Vec<(String, String)> {
        let mut e = Vec::new();
        for (k, name) in ["actuator", "load_motor"].iter().enumerate() {
            if let Some(z) = self.zero_offset_v[k] {
                e.push((format!("{name}.amplifier.zero_offset_v"), format!("{z:?}")));
            }
            e.push((
                format!("{name}.encoder.direction"),
                format!("{:?}", self.direction[k]),
            ));
        }
        e.push((
            "load_motor.amplifier.polarity".into(),
            format!("{:?}", self.load_polarity),
        ));
        e
    }
}

impl std::fmt::Display for Calibration {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (k, name) in ["actuator", "load motor"].iter().enumerate() {
            match (self.zero_offset_v[k], self.measured_gain[k]) {
                (Some(z), Some(g)) => writeln!(
                    f,
                    "{name}: zero-current DAC output {:.3} mV, measured gain {g:.4} A/V, encoder {:?}",
                    z * 1e3,
                    self.direction[k]
                )?,
                _ => writeln!(
                    f,
                    "{name}: zero offset not measured (no current sense), encoder {:?}",
                    self.direction[k]
                )?,
            }
        }
        write!(
            f,
            "load motor polarity {:?}; the actuator push moved the encoders {} and {} counts",
            self.load_polarity, self.push_counts[0], self.push_counts[1]
        )
    }
}

/// Runs the procedure and steps time forward as it goes.
struct Run<'a, W: Wait> {
    io: &'a mut Pa228Io,
    wait: &'a mut W,
    t: f64,
}

impl<W: Wait> Run<'_, W> {
    /// Holds (u1, i2) for `seconds`, re-applying each sample; returns the last sample.
    fn hold(&mut self, u1: f64, i2: f64, seconds: f64) -> Result<Sample, Pa228Error> {
        let dt = self.io.dt();
        let n = (seconds / dt).round().max(1.0) as usize;
        let mut s = *self.io.last_sample();
        for _ in 0..n {
            self.step(u1, i2)?;
            s = *self.io.last_sample();
        }
        Ok(s)
    }

    fn step(&mut self, u1: f64, i2: f64) -> Result<(), Pa228Error> {
        if self.io.stop_requested() {
            return Err(Pa228Error::Stopped(
                "calibration interrupted by a signal".into(),
            ));
        }
        let applied = self.io.actuate(u1, i2)?;
        if applied.zeroed && (u1 != 0.0 || i2 != 0.0) {
            return Err(Pa228Error::Stopped(
                "the outputs are latched at zero (e-stop)".into(),
            ));
        }
        self.t += self.wait.wait(self.io, self.io.dt())?;
        self.io.sample(self.t)?;
        Ok(())
    }

    /// Mean measured current of motor `k` and mean applied input (V) over `samples` with
    /// command `u` (V at the input) on motor `k` and zero on the other.
    fn probe(
        &mut self,
        k: usize,
        cmd: f64,
        gain: f64,
        plan: &CalibrationPlan,
    ) -> Result<(f64, f64), Pa228Error> {
        let (u1, i2) = if k == 0 {
            (cmd / gain, 0.0)
        } else {
            (0.0, cmd)
        };
        self.hold(u1, i2, plan.settle)?;
        let (mut si, mut su) = (0.0, 0.0);
        for _ in 0..plan.samples {
            self.step(u1, i2)?;
            let s = self.io.last_sample();
            let a = self.io.last_applied();
            let (i, u) = if k == 0 {
                (s.actuator.current, a.actuator.u)
            } else {
                (s.load_motor.current, a.load_motor.u)
            };
            si += i.unwrap_or(0.0);
            su += u;
        }
        let n = plan.samples as f64;
        Ok((su / n, si / n))
    }
}

/// Raw counter position of `s` (direction undone) for `[actuator, load motor]`.
fn raw_counts(s: &Sample, cfg: &Pa228Config) -> [i64; 2] {
    [
        s.actuator.count * cfg.actuator.encoder.direction.sign(),
        s.load_motor.count * cfg.load_motor.encoder.direction.sign(),
    ]
}

/// Calibrates the rig open in `io` (opened with `cfg`); leaves the outputs at zero.
pub fn calibrate<W: Wait>(
    io: &mut Pa228Io,
    cfg: &Pa228Config,
    plan: &CalibrationPlan,
    wait: &mut W,
) -> Result<Calibration, Pa228Error> {
    let result = run(io, cfg, plan, wait);
    let zeroed = io.zero();
    let cal = result?;
    zeroed?;
    Ok(cal)
}

fn run<W: Wait>(
    io: &mut Pa228Io,
    cfg: &Pa228Config,
    plan: &CalibrationPlan,
    wait: &mut W,
) -> Result<Calibration, Pa228Error> {
    for (name, axis) in cfg.axes() {
        let lim = axis.amplifier.i_limit;
        if plan.probe_current >= lim || plan.push_current > lim {
            return Err(Pa228Error::Config(format!(
                "the calibration currents ({} A probe, {} A push) must stay within the {name} current limit {lim} A",
                plan.probe_current, plan.push_current
            )));
        }
    }
    let t0 = io.last_sample().t;
    let mut r = Run { io, wait, t: t0 };
    let mut zero_offset_v = [None, None];
    let mut measured_gain = [None, None];
    for (k, (name, axis)) in cfg.axes().into_iter().enumerate() {
        if axis.current_sense.is_none() {
            continue;
        }
        let amp = &axis.amplifier;
        let points =
            [-plan.probe_current, 0.0, plan.probe_current].map(|c| r.probe(k, c, amp.gain, plan));
        let mut pts = Vec::with_capacity(3);
        for p in points {
            pts.push(p?);
        }
        // Least-squares line i = a + b·u.
        let n = pts.len() as f64;
        let mu = pts.iter().map(|p| p.0).sum::<f64>() / n;
        let mi = pts.iter().map(|p| p.1).sum::<f64>() / n;
        let suu: f64 = pts.iter().map(|p| (p.0 - mu).powi(2)).sum();
        let sui: f64 = pts.iter().map(|p| (p.0 - mu) * (p.1 - mi)).sum();
        let b = sui / suu;
        let a = mi - b * mu;
        if !(b.abs() > 0.5 * amp.gain && b.abs() < 2.0 * amp.gain) {
            return Err(Pa228Error::Config(format!(
                "{name}: the measured current does not follow the command (slope {b:.4} A/V, configured gain {} A/V); check the current-sense wiring and `amps_per_volt`",
                amp.gain
            )));
        }
        let u0 = -a / b;
        zero_offset_v[k] = Some(amp.polarity.sign() * u0 + amp.zero_offset_v);
        measured_gain[k] = Some(b.abs());
        r.hold(0.0, 0.0, plan.settle)?;
    }
    // Actuator push: the direction of positive current.
    let start = raw_counts(r.io.last_sample(), cfg);
    r.hold(
        plan.push_current / cfg.actuator.amplifier.gain,
        0.0,
        plan.push_time,
    )?;
    let end = raw_counts(&r.hold(0.0, 0.0, plan.rest)?, cfg);
    let push = [end[0] - start[0], end[1] - start[1]];
    let mut direction = [Direction::Forward; 2];
    for k in 0..2 {
        if push[k].abs() < plan.min_counts {
            return Err(Pa228Error::Config(format!(
                "the actuator push ({} A for {} s) moved the {} encoder {} counts, fewer than {}; free the shaft, check the encoder wiring, or raise the push current",
                plan.push_current,
                plan.push_time,
                ["actuator", "load motor"][k],
                push[k],
                plan.min_counts
            )));
        }
        direction[k] = if push[k] > 0 {
            Direction::Forward
        } else {
            Direction::Reversed
        };
    }
    // Load-motor push: does positive current turn the shaft the same way?
    let start = raw_counts(r.io.last_sample(), cfg);
    r.hold(0.0, plan.push_current, plan.push_time)?;
    let end = raw_counts(&r.hold(0.0, 0.0, plan.rest)?, cfg);
    let moved = [
        (end[0] - start[0]) * direction[0].sign(),
        (end[1] - start[1]) * direction[1].sign(),
    ];
    if moved[0].abs() < plan.min_counts || moved[0].signum() != moved[1].signum() {
        return Err(Pa228Error::Config(format!(
            "the load-motor push ({} A for {} s) moved the encoders {} and {} counts (positive direction); expected both at least {} the same way",
            plan.push_current, plan.push_time, moved[0], moved[1], plan.min_counts
        )));
    }
    let load_polarity = if moved[0] > 0 {
        cfg.load_motor.amplifier.polarity
    } else {
        cfg.load_motor.amplifier.polarity.flipped()
    };
    Ok(Calibration {
        zero_offset_v,
        measured_gain,
        direction,
        load_polarity,
        push_counts: push,
    })
}

/// Replaces the value of the field at `field` (a dotted path such as
/// `actuator.encoder.direction`) in RON text by `value`; the field must be written in the
/// text.
pub fn set_field(src: &str, field: &str, value: &str) -> Result<String, String> {
    let key = field.rsplit('.').next().unwrap_or(field);
    let (line, col) = locate(src, field);
    let start = offset_of(src, line, col);
    if !src[start..].starts_with(key) || line_col(src, start) != (line, col) {
        return Err(format!(
            "field `{field}` is not written in the file; add `{key}: {value},`"
        ));
    }
    let after_key = start + key.len();
    let colon = after_key
        + src[after_key..]
            .find(':')
            .ok_or_else(|| format!("field `{field}` has no `:`"))?;
    let rest = &src[colon + 1..];
    let lead = rest.len() - rest.trim_start_matches([' ', '\t']).len();
    let vstart = colon + 1 + lead;
    let tail = &src[vstart..];
    let mut end = tail.len();
    for (i, c) in tail.char_indices() {
        if matches!(c, ',' | ')' | '\n')
            || tail[i..].starts_with("//")
            || tail[i..].starts_with("/*")
        {
            end = i;
            break;
        }
    }
    let vend = vstart + tail[..end].trim_end().len();
    Ok(format!("{}{value}{}", &src[..vstart], &src[vend..]))
}

/// Byte offset of 1-based (line, column) in `src`.
fn offset_of(src: &str, line: usize, col: usize) -> usize {
    let mut off = 0;
    for (n, l) in src.split_inclusive('\n').enumerate() {
        if n + 1 == line {
            return off + l.char_indices().nth(col - 1).map_or(l.len(), |(i, _)| i);
        }
        off += l.len();
    }
    src.len()
}

/// Writes the calibrated values into the RON file at `path` in place (comments and layout
/// kept), after checking that the result still parses and validates.
pub fn write_back(path: &Path, cal: &Calibration) -> Result<(), ParamError> {
    let mut src = hil_config::read_source(path)?;
    for (field, value) in cal.edits() {
        src = set_field(&src, &field, &value).map_err(|m| {
            let (l, c) = locate(&src, &field);
            ParamError::new(path, l, c, m)
        })?;
    }
    Pa228Config::parse(&src, path)?;
    let tmp = path.with_extension("ron.tmp");
    std::fs::write(&tmp, &src)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| ParamError::new(path, 1, 1, format!("cannot write the calibrated file: {e}")))
}

#[cfg(test)]
mod tests {
    use super::set_field;

    const SRC: &str = "Cfg(\n    a: (x: 1.0, // one\n        y: Forward),\n    b: (x: -2e-3 /* two */, y: Reversed),\n)\n";

    #[test]
    fn fields_are_replaced_in_place() {
        let s = set_field(SRC, "a.x", "0.5").unwrap();
        assert!(s.contains("a: (x: 0.5, // one"), "{s}");
        let s = set_field(&s, "a.y", "Reversed").unwrap();
        assert!(s.contains("        y: Reversed),"), "{s}");
        let s = set_field(&s, "b.x", "7.0").unwrap();
        assert!(s.contains("b: (x: 7.0 /* two */, y: Reversed)"), "{s}");
        assert_eq!(s.lines().count(), SRC.lines().count());
    }

    #[test]
    fn a_missing_field_is_named() {
        let e = set_field(SRC, "a.z", "1.0").unwrap_err();
        assert!(e.contains("field `a.z` is not written"), "{e}");
    }
}
