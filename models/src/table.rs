//! Piecewise-linear tables `y(x)`, e.g. read from a CSV file (signals and active loads).

use crate::params::{ParamError, read_csv};
use std::path::Path;

/// A piecewise-linear table `y(x)` read from CSV (first column x strictly increasing).
#[derive(Clone, Debug)]
pub struct Table {
    x: Vec<f64>,
    y: Vec<f64>,
    periodic: bool,
    last: usize,
}

impl Table {
    /// Table from points; `x` must be strictly increasing. `periodic` repeats it with period
    /// `x_last − x_first`; otherwise the end values are held.
    pub fn new(x: Vec<f64>, y: Vec<f64>, periodic: bool) -> Result<Self, String> {
        if x.is_empty() || x.len() != y.len() {
            return Err("the table needs at least one row of two numbers".into());
        }
        if x.windows(2).any(|w| w[1] <= w[0]) {
            return Err("the first column must be strictly increasing".into());
        }
        Ok(Table {
            x,
            y,
            periodic,
            last: 0,
        })
    }

    /// Reads a two-column CSV (x, y); `column` selects the y column (1 = second column).
    pub fn from_csv(path: &Path, column: usize, periodic: bool) -> Result<Self, ParamError> {
        let rows = read_csv(path, column + 1)?;
        let x = rows.iter().map(|r| r[0]).collect();
        let y = rows.iter().map(|r| r[column]).collect();
        Table::new(x, y, periodic).map_err(|m| ParamError::new(path, 1, 1, m))
    }

    /// Interpolated value at `x`.
    pub fn value(&mut self, x: f64) -> f64 {
        let n = self.x.len();
        if n == 1 {
            return self.y[0];
        }
        let (x0, x1) = (self.x[0], self.x[n - 1]);
        let x = if self.periodic {
            x0 + (x - x0).rem_euclid(x1 - x0)
        } else {
            x
        };
        if x <= x0 {
            return self.y[0];
        }
        if x >= x1 {
            return self.y[n - 1];
        }
        if self.x[self.last] > x {
            self.last = 0;
        }
        while self.x[self.last + 1] < x {
            self.last += 1;
        }
        let k = self.last;
        let f = (x - self.x[k]) / (self.x[k + 1] - self.x[k]);
        self.y[k] + f * (self.y[k + 1] - self.y[k])
    }
}
