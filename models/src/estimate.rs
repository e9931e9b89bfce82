//! Speed and acceleration estimators from encoder counts.
//!
//! [`FilteredDifference`]: finite difference of the quantised angle, then a first-order
//! low-pass (cut-off `cutoff_hz`, discretised exactly: a = e^(−2π f_c T)) on speed and on the
//! difference of the filtered speed for acceleration. Bandwidth ≈ f_c; the speed noise of
//! raw differencing is a uniform quantisation error of ±q/T (3.14 rad/s at 1 kHz with
//! q = 2π/2000), attenuated by the filter roughly as √(f_c·2T) for white noise.

use serde::{Deserialize, Serialize};

/// A speed/acceleration estimate, rad/s and rad/s².
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Estimate {
    /// Angle, rad.
    pub theta: f64,
    /// Speed, rad/s.
    pub omega: f64,
    /// Acceleration, rad/s².
    pub alpha: f64,
}

/// Which estimator a load model uses, as written in graph files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum EstimatorSpec {
    /// Finite difference followed by a first-order low-pass of cut-off `cutoff_hz` (Hz);
    /// `cutoff_hz: 0` disables the filter (raw differencing).
    FilteredDifference {
        /// Low-pass cut-off, Hz (0 = none).
        cutoff_hz: f64,
    },
}

impl Default for EstimatorSpec {
    fn default() -> Self {
        EstimatorSpec::FilteredDifference { cutoff_hz: 100.0 }
    }
}

/// Finite difference + first-order low-pass, for speed and acceleration.
#[derive(Debug, Clone)]
pub struct FilteredDifference {
    q: f64,
    dt: f64,
    a: f64,
    last_theta: Option<f64>,
    omega: f64,
    last_omega: f64,
    alpha: f64,
}

impl FilteredDifference {
    /// `q`: rad per count, `dt`: sample period s, `cutoff_hz`: low-pass cut-off (0 = none).
    pub fn new(q: f64, dt: f64, cutoff_hz: f64) -> Self {
        let a = if cutoff_hz > 0.0 {
            (-2.0 * std::f64::consts::PI * cutoff_hz * dt).exp()
        } else {
            0.0
        };
        FilteredDifference {
            q,
            dt,
            a,
            last_theta: None,
            omega: 0.0,
            last_omega: 0.0,
            alpha: 0.0,
        }
    }

    /// Feeds the encoder count of the current sample; returns the estimate.
    pub fn update(&mut self, count: i64) -> Estimate {
        let theta = count as f64 * self.q;
        let raw = match self.last_theta {
            Some(prev) => (theta - prev) / self.dt,
            None => 0.0,
        };
        self.last_theta = Some(theta);
        self.omega = self.a * self.omega + (1.0 - self.a) * raw;
        let raw_alpha = (self.omega - self.last_omega) / self.dt;
        self.last_omega = self.omega;
        self.alpha = self.a * self.alpha + (1.0 - self.a) * raw_alpha;
        Estimate {
            theta,
            omega: self.omega,
            alpha: self.alpha,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_speed_is_recovered() {
        // 2000 counts/rev, 1 kHz, 10 counts per sample = 31.4159 rad/s exactly.
        let q = 2.0 * std::f64::consts::PI / 2000.0;
        let mut e = FilteredDifference::new(q, 1e-3, 50.0);
        let mut last = Estimate::default();
        for k in 0..2000 {
            last = e.update(10 * k);
        }
        // After 2 s (100 time constants) the filter has settled to within 1e-9 relative.
        assert!((last.omega - 10.0 * q / 1e-3).abs() < 1e-9 * last.omega);
        assert!(last.alpha.abs() < 1e-6);
    }
}
