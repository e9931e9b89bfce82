//! A GPIO input read through its sysfs `value` file (`/sys/class/gpio/gpioN/value`, the
//! text `0` or `1`), opened once and read with `pread`.

use super::error::Pa228Error;
use super::sysfs::{Access, ValueFile};
use std::path::Path;

/// A GPIO input.
#[derive(Debug)]
pub struct GpioInput {
    value: ValueFile,
}

impl GpioInput {
    /// Opens the `value` file at `path` and reads it once.
    pub fn open(path: &Path) -> Result<GpioInput, Pa228Error> {
        let g = GpioInput {
            value: ValueFile::open(path, Access::Read)?,
        };
        g.read()?;
        Ok(g)
    }

    /// The level: true for `1`, false for `0`; anything else is an error naming the file.
    pub fn read(&self) -> Result<bool, Pa228Error> {
        match self.value.read_i64() {
            Ok(1) => Ok(true),
            Ok(0) => Ok(false),
            Ok(v) => Err(Pa228Error::Parse {
                path: self.value.path().to_path_buf(),
                text: v.to_string(),
                expected: "a GPIO level, 0 or 1".into(),
            }),
            Err(e) => Err(e),
        }
    }
}
