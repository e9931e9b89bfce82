//! sysfs value files and device lookup.
//!
//! A value file (an IIO `out_voltage0_raw`, a counter `count`) is opened once and then read
//! with `pread` and written with `pwrite` at offset 0: sysfs regenerates the text of an
//! attribute on every read at offset 0 and takes each write as one whole value, so no
//! open/close or seek is needed per cycle. A value is the first line of the file (sysfs
//! attributes are one line; a regular file standing in for one may hold a longer old value
//! after a shorter one was written over it).
//!
//! Like the kernel's kernfs, which refuses to open an attribute for writing when its mode has
//! no write bit even for root, a file whose mode has no write (read) bit is refused here for
//! writing (reading), so that a fake tree behaves like sysfs under root too.
//!
//! Devices are found under a *device root* that prefixes every path (`/` on a real PC, a
//! temporary folder for a fake tree): by the `name` attribute of the devices of a bus, or by
//! a path.

use super::config::DeviceSpec;
use super::error::Pa228Error;
use std::fs::{File, OpenOptions};
use std::os::unix::fs::{FileExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Longest value text read from a file, bytes (sysfs attributes are at most a page; the
/// values read per cycle are short numbers).
const READ_BUF: usize = 256;

/// How a value file is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read only.
    Read,
    /// Written only.
    Write,
    /// Read and written.
    ReadWrite,
}

impl Access {
    fn reads(self) -> bool {
        matches!(self, Access::Read | Access::ReadWrite)
    }
    fn writes(self) -> bool {
        matches!(self, Access::Write | Access::ReadWrite)
    }
}

/// Checks that `path` exists and that its mode allows `access` (any of the user, group and
/// other bits, as kernfs checks); the error names the file and what is missing.
pub fn check_access(path: &Path, access: Access) -> Result<(), Pa228Error> {
    let meta = std::fs::metadata(path).map_err(|e| Pa228Error::io(path, "find", e))?;
    let mode = meta.permissions().mode();
    if access.writes() && mode & 0o222 == 0 {
        return Err(Pa228Error::Access {
            path: path.to_path_buf(),
            message: format!("is read-only (mode {:o}) but must be written", mode & 0o777),
        });
    }
    if access.reads() && mode & 0o444 == 0 {
        return Err(Pa228Error::Access {
            path: path.to_path_buf(),
            message: format!("is write-only (mode {:o}) but must be read", mode & 0o777),
        });
    }
    Ok(())
}

/// A sysfs attribute opened once, read with `pread` and written with `pwrite` at offset 0.
#[derive(Debug)]
pub struct ValueFile {
    file: File,
    path: PathBuf,
}

impl ValueFile {
    /// Opens `path` for `access`; a missing file or a mode that does not allow the access is
    /// an error naming the file.
    pub fn open(path: &Path, access: Access) -> Result<ValueFile, Pa228Error> {
        check_access(path, access)?;
        let file = OpenOptions::new()
            .read(access.reads())
            .write(access.writes())
            .open(path)
            .map_err(|e| Pa228Error::io(path, "open", e))?;
        Ok(ValueFile {
            file,
            path: path.to_path_buf(),
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The open file (for a duplicate descriptor used by the safety net).
    pub fn file(&self) -> &File {
        &self.file
    }

    /// Reads the value: the first line at offset 0, without surrounding white space.
    pub fn read_text<'a>(&self, buf: &'a mut [u8; READ_BUF]) -> Result<&'a str, Pa228Error> {
        let n = self
            .file
            .read_at(buf, 0)
            .map_err(|e| Pa228Error::io(&self.path, "read", e))?;
        let bytes = &buf[..n];
        let line = bytes.split(|&b| b == b'\n').next().unwrap_or(&[]);
        std::str::from_utf8(line)
            .map(str::trim)
            .map_err(|_| self.parse_error(&String::from_utf8_lossy(line), "text"))
    }

    /// Reads the value as an owned string (set-up time only).
    pub fn read_string(&self) -> Result<String, Pa228Error> {
        let mut buf = [0u8; READ_BUF];
        Ok(self.read_text(&mut buf)?.to_string())
    }

    /// Reads a signed integer (an IIO raw code).
    pub fn read_i64(&self) -> Result<i64, Pa228Error> {
        let mut buf = [0u8; READ_BUF];
        let t = self.read_text(&mut buf)?;
        t.parse().map_err(|_| self.parse_error(t, "an integer"))
    }

    /// Reads an unsigned integer (a counter count).
    pub fn read_u64(&self) -> Result<u64, Pa228Error> {
        let mut buf = [0u8; READ_BUF];
        let t = self.read_text(&mut buf)?;
        t.parse()
            .map_err(|_| self.parse_error(t, "a non-negative integer"))
    }

    /// Reads a finite decimal number (an IIO scale or offset such as `0.610351562`).
    pub fn read_f64(&self) -> Result<f64, Pa228Error> {
        let mut buf = [0u8; READ_BUF];
        let t = self.read_text(&mut buf)?;
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.parse_error(t, "a decimal number")),
        }
    }

    /// Writes an integer as one value (`"-12\n"`), formatted without allocating.
    pub fn write_i64(&self, v: i64) -> Result<(), Pa228Error> {
        let mut buf = [0u8; 24];
        let n = format_i64(v, &mut buf);
        self.write_bytes(&buf[..n])
    }

    /// Writes a text value (`"quadrature x4"`), with a newline as `echo` would.
    pub fn write_str(&self, s: &str) -> Result<(), Pa228Error> {
        let mut v = s.as_bytes().to_vec();
        v.push(b'\n');
        self.write_bytes(&v)
    }

    fn write_bytes(&self, b: &[u8]) -> Result<(), Pa228Error> {
        match self.file.write_at(b, 0) {
            Ok(n) if n == b.len() => Ok(()),
            Ok(n) => Err(Pa228Error::io(
                &self.path,
                "write",
                std::io::Error::other(format!("short write: {n} of {} bytes", b.len())),
            )),
            Err(e) => Err(Pa228Error::io(&self.path, "write", e)),
        }
    }

    fn parse_error(&self, text: &str, expected: &str) -> Pa228Error {
        Pa228Error::Parse {
            path: self.path.clone(),
            text: text.chars().take(40).collect(),
            expected: expected.to_string(),
        }
    }
}

/// Formats `v` and a newline into `buf`; returns the length. No allocation (also used from
/// the signal handler's pre-formatted zero values).
pub fn format_i64(v: i64, buf: &mut [u8; 24]) -> usize {
    let mut tmp = [0u8; 20];
    let mut n = 0;
    let mut u = v.unsigned_abs();
    loop {
        tmp[n] = b'0' + (u % 10) as u8;
        u /= 10;
        n += 1;
        if u == 0 {
            break;
        }
    }
    let mut len = 0;
    if v < 0 {
        buf[0] = b'-';
        len = 1;
    }
    for k in (0..n).rev() {
        buf[len] = tmp[k];
        len += 1;
    }
    buf[len] = b'\n';
    len + 1
}

/// A bus whose devices are looked up by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bus {
    /// Industrial I/O: `/sys/bus/iio/devices/iio:deviceN`.
    Iio,
    /// Generic counter: `/sys/bus/counter/devices/counterN`.
    Counter,
}

impl Bus {
    /// Folder of the bus's devices, relative to the device root.
    pub fn dir(self) -> &'static str {
        match self {
            Bus::Iio => "sys/bus/iio/devices",
            Bus::Counter => "sys/bus/counter/devices",
        }
    }

    /// Prefix of the device folders (IIO triggers, also in that folder, are skipped).
    fn prefix(self) -> &'static str {
        match self {
            Bus::Iio => "iio:device",
            Bus::Counter => "counter",
        }
    }

    fn what(self) -> &'static str {
        match self {
            Bus::Iio => "IIO device",
            Bus::Counter => "counter device",
        }
    }
}

/// `path` under the device root: `root` joined with `path` without its leading `/`.
pub fn under_root(root: &Path, path: &str) -> PathBuf {
    root.join(path.trim_start_matches('/'))
}

/// The folder of the device `spec` on `bus` under `root`. By name: the one device whose
/// `name` attribute equals it (none or several is an error listing what was found). By
/// path: that folder, which must exist.
pub fn find_device(root: &Path, bus: Bus, spec: &DeviceSpec) -> Result<PathBuf, Pa228Error> {
    match spec {
        DeviceSpec::Path(p) => {
            let dir = under_root(root, p);
            if dir.is_dir() {
                Ok(dir)
            } else {
                Err(Pa228Error::NotFound {
                    path: dir,
                    message: format!("no {} folder at this path", bus.what()),
                })
            }
        }
        DeviceSpec::Name(name) => {
            let bus_dir = root.join(bus.dir());
            let entries = std::fs::read_dir(&bus_dir).map_err(|e| Pa228Error::NotFound {
                path: bus_dir.clone(),
                message: format!(
                    "cannot list the {}s ({e}); is the driver loaded, or is --device-root right?",
                    bus.what()
                ),
            })?;
            let mut found = Vec::new();
            let mut matches = Vec::new();
            let mut dirs: Vec<PathBuf> = entries
                .filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with(bus.prefix()))
                .map(|e| e.path())
                .collect();
            dirs.sort();
            for dir in dirs {
                let Ok(n) = std::fs::read_to_string(dir.join("name")) else {
                    continue;
                };
                let n = n.lines().next().unwrap_or("").trim().to_string();
                if n == *name {
                    matches.push(dir.clone());
                }
                found.push(format!(
                    "{} ({n})",
                    dir.file_name().unwrap_or_default().to_string_lossy()
                ));
            }
            match matches.len() {
                1 => Ok(matches.remove(0)),
                0 => Err(Pa228Error::NotFound {
                    path: bus_dir,
                    message: format!(
                        "no {} named `{name}`; found {}",
                        bus.what(),
                        if found.is_empty() {
                            "none".to_string()
                        } else {
                            found.join(", ")
                        }
                    ),
                }),
                _ => Err(Pa228Error::NotFound {
                    path: bus_dir,
                    message: format!(
                        "{} {}s are named `{name}` ({}); name the device by `Path(...)`",
                        matches.len(),
                        bus.what(),
                        matches
                            .iter()
                            .map(|d| d.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                }),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integers_format_like_printf() {
        for v in [0i64, 7, -7, 32768, -32768, i64::MAX, i64::MIN] {
            let mut buf = [0u8; 24];
            let n = format_i64(v, &mut buf);
            assert_eq!(std::str::from_utf8(&buf[..n]).unwrap(), format!("{v}\n"));
        }
    }

    #[test]
    fn paths_go_under_the_root() {
        assert_eq!(
            under_root(Path::new("/tmp/x"), "/sys/class/gpio/gpio5/value"),
            PathBuf::from("/tmp/x/sys/class/gpio/gpio5/value")
        );
        assert_eq!(
            under_root(Path::new("/"), "/sys/bus"),
            PathBuf::from("/sys/bus")
        );
    }
}
