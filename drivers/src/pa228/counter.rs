//! Linux counter subsystem: an encoder count (`/sys/bus/counter/devices/counterX/countY`).
//!
//! The kernel ABI: `count` holds the count as an unsigned decimal; `function` selects the
//! decoding (`quadrature x4` counts every edge of A and B) among the lines of
//! `function_available`; `ceiling` is the upper limit: counting up past it the count goes
//! back to 0 (and from 0 down to the ceiling), so it runs over `ceiling + 1` values; `enable`
//! (boolean) starts or pauses counting; `direction` (read only, `forward`/`backward`) is the
//! last direction seen. Signals are `signalZ/signal` (`high`/`low`); an index wired as a
//! signal is read there (its preset action is device-specific and not used here).
//!
//! At open: `function` is set to `quadrature x4` (if it is not already), the configured
//! ceiling is written, `enable` is set to 1, and the count read then is the reference
//! (angle 0). Each read unwraps the count across the ceiling and rejects a change larger
//! than physically possible.

use super::error::Pa228Error;
use super::sysfs::{Access, ValueFile, check_access};
use std::path::{Path, PathBuf};

/// The decoding function this layer uses.
pub const QUADRATURE_X4: &str = "quadrature x4";

/// Folder of count `n` of the counter device folder `dev`.
pub fn count_dir(dev: &Path, n: u32) -> PathBuf {
    dev.join(format!("count{n}"))
}

/// The `signal` file of signal `z` of `dev`.
pub fn signal_file(dev: &Path, z: u32) -> PathBuf {
    dev.join(format!("signal{z}")).join("signal")
}

/// The change from raw reading `prev` to `now` on a counter that runs over `modulus`
/// values (0..modulus), taken as the shortest way round: in (−modulus/2, modulus/2].
pub fn wrap_delta(prev: u64, now: u64, modulus: u128) -> i128 {
    let m = modulus as i128;
    let d = (now as i128 - prev as i128).rem_euclid(m);
    if d > m / 2 { d - m } else { d }
}

/// One encoder count, opened and set up.
#[derive(Debug)]
pub struct CounterChannel {
    count: ValueFile,
    modulus: u128,
    last_raw: u64,
    /// Unwrapped count since open, counts.
    position: i128,
    index: Option<ValueFile>,
}

impl CounterChannel {
    /// Opens count `n` of the counter folder `dev`, sets it up (function, `ceiling` if
    /// given, enable) and takes the current count as the reference.
    pub fn open(
        dev: &Path,
        n: u32,
        ceiling: Option<u64>,
        index_signal: Option<u32>,
    ) -> Result<CounterChannel, Pa228Error> {
        let dir = count_dir(dev, n);
        if !dir.is_dir() {
            return Err(Pa228Error::NotFound {
                path: dir,
                message: "no such count on this counter device".into(),
            });
        }
        set_function(&dir)?;
        let ceiling_path = dir.join("ceiling");
        if let Some(c) = ceiling {
            ValueFile::open(&ceiling_path, Access::Write)?.write_str(&c.to_string())?;
        }
        let modulus = if ceiling_path.exists() {
            let c = ValueFile::open(&ceiling_path, Access::Read)?.read_u64()?;
            if c == 0 {
                return Err(Pa228Error::Setup {
                    path: ceiling_path,
                    message: "ceiling is 0: the count cannot move; write a ceiling ≥ 1 or set `ceiling` in the configuration".into(),
                });
            }
            c as u128 + 1
        } else {
            1u128 << 64
        };
        let enable = dir.join("enable");
        if enable.exists() {
            ValueFile::open(&enable, Access::Write)?.write_i64(1)?;
        }
        let count = ValueFile::open(&dir.join("count"), Access::Read)?;
        let index = index_signal
            .map(|z| ValueFile::open(&signal_file(dev, z), Access::Read))
            .transpose()?;
        let mut c = CounterChannel {
            count,
            modulus,
            last_raw: 0,
            position: 0,
            index,
        };
        c.last_raw = c.read_raw()?;
        if let Some(i) = &c.index {
            parse_level(i)?;
        }
        Ok(c)
    }

    /// Number of values the count runs over (ceiling + 1; 2⁶⁴ without a ceiling).
    pub fn modulus(&self) -> u128 {
        self.modulus
    }

    /// The `count` file.
    pub fn path(&self) -> &Path {
        self.count.path()
    }

    fn read_raw(&self) -> Result<u64, Pa228Error> {
        let raw = self.count.read_u64()?;
        if raw as u128 >= self.modulus {
            return Err(Pa228Error::Parse {
                path: self.count.path().to_path_buf(),
                text: raw.to_string(),
                expected: format!("a count within 0..={} (the ceiling)", self.modulus - 1),
            });
        }
        Ok(raw)
    }

    /// Reads the count and returns the change since the last read, counts. A change of more
    /// than `max_delta` is refused ([`Pa228Error::CountJump`], `axis` and `interval_s` for
    /// the message) and the position is not updated.
    pub fn read_delta(
        &mut self,
        max_delta: u64,
        axis: &'static str,
        interval_s: f64,
    ) -> Result<i128, Pa228Error> {
        let raw = self.read_raw()?;
        let delta = wrap_delta(self.last_raw, raw, self.modulus);
        if delta.unsigned_abs() > max_delta as u128 || 2 * max_delta as u128 >= self.modulus {
            return Err(Pa228Error::CountJump {
                path: self.count.path().to_path_buf(),
                axis,
                delta,
                max: max_delta,
                interval_ms: interval_s * 1e3,
            });
        }
        self.last_raw = raw;
        self.position += delta;
        Ok(delta)
    }

    /// Unwrapped count since open (before the configured direction), counts.
    pub fn position(&self) -> i128 {
        self.position
    }

    /// Level of the index signal, if one is configured.
    pub fn index(&self) -> Result<Option<bool>, Pa228Error> {
        self.index.as_ref().map(parse_level).transpose()
    }
}

/// `high` → true, `low` → false.
fn parse_level(f: &ValueFile) -> Result<bool, Pa228Error> {
    match f.read_string()?.as_str() {
        "high" => Ok(true),
        "low" => Ok(false),
        t => Err(Pa228Error::Parse {
            path: f.path().to_path_buf(),
            text: t.to_string(),
            expected: "`high` or `low`".into(),
        }),
    }
}

/// Sets `function` of the count folder `dir` to `quadrature x4` unless it is already.
fn set_function(dir: &Path) -> Result<(), Pa228Error> {
    let path = dir.join("function");
    let current = ValueFile::open(&path, Access::Read)?.read_string()?;
    if current == QUADRATURE_X4 {
        return Ok(());
    }
    check_function_available(dir)?;
    let f = ValueFile::open(&path, Access::ReadWrite)?;
    f.write_str(QUADRATURE_X4)?;
    let now = f.read_string()?;
    if now != QUADRATURE_X4 {
        return Err(Pa228Error::Setup {
            path,
            message: format!("wrote `{QUADRATURE_X4}` but the function reads `{now}`"),
        });
    }
    Ok(())
}

/// Checks `function_available` (when present) lists `quadrature x4`.
fn check_function_available(dir: &Path) -> Result<(), Pa228Error> {
    let avail = dir.join("function_available");
    if !avail.exists() {
        return Ok(());
    }
    let text = std::fs::read_to_string(&avail).map_err(|e| Pa228Error::io(&avail, "read", e))?;
    if text.lines().any(|l| l.trim() == QUADRATURE_X4) {
        Ok(())
    } else {
        Err(Pa228Error::Setup {
            path: avail,
            message: format!(
                "this count cannot decode `{QUADRATURE_X4}` (it offers: {}); wire the encoder to a quadrature counter",
                text.lines().map(str::trim).collect::<Vec<_>>().join(", ")
            ),
        })
    }
}

/// Checks what [`CounterChannel::open`] needs: the count folder, a readable numeric
/// `count`, a `function` that is `quadrature x4` or can be set to it, a writable `ceiling`
/// when one is configured, a writable `enable` when present, and the index signal.
pub fn check_count(
    dev: &Path,
    n: u32,
    ceiling: Option<u64>,
    index_signal: Option<u32>,
) -> Vec<Pa228Error> {
    let dir = count_dir(dev, n);
    if !dir.is_dir() {
        return vec![Pa228Error::NotFound {
            path: dir,
            message: "no such count on this counter device".into(),
        }];
    }
    let mut problems = Vec::new();
    if let Err(e) = ValueFile::open(&dir.join("count"), Access::Read).and_then(|f| f.read_u64()) {
        problems.push(e);
    }
    let function = dir.join("function");
    match ValueFile::open(&function, Access::Read).and_then(|f| f.read_string()) {
        Ok(f) if f == QUADRATURE_X4 => {}
        Ok(_) => {
            if let Err(e) =
                check_function_available(&dir).and_then(|_| check_access(&function, Access::Write))
            {
                problems.push(e);
            }
        }
        Err(e) => problems.push(e),
    }
    let ceiling_path = dir.join("ceiling");
    if ceiling.is_some() {
        if let Err(e) = check_access(&ceiling_path, Access::ReadWrite) {
            problems.push(e);
        }
    } else if ceiling_path.exists()
        && let Err(e) = ValueFile::open(&ceiling_path, Access::Read).and_then(|f| f.read_u64())
    {
        problems.push(e);
    }
    let enable = dir.join("enable");
    if enable.exists()
        && let Err(e) = check_access(&enable, Access::Write)
    {
        problems.push(e);
    }
    if let Some(z) = index_signal
        && let Err(e) =
            ValueFile::open(&signal_file(dev, z), Access::Read).and_then(|f| parse_level(&f))
    {
        problems.push(e);
    }
    problems
}

#[cfg(test)]
mod tests {
    use super::wrap_delta;

    #[test]
    fn deltas_take_the_short_way_round() {
        let m = 2000u128; // ceiling 1999
        assert_eq!(wrap_delta(1990, 5, m), 15);
        assert_eq!(wrap_delta(5, 1990, m), -15);
        assert_eq!(wrap_delta(100, 100, m), 0);
        assert_eq!(wrap_delta(0, 1000, m), 1000);
        let full = 1u128 << 64;
        assert_eq!(wrap_delta(u64::MAX, 2, full), 3);
        assert_eq!(wrap_delta(1, u64::MAX, full), -2);
    }
}
