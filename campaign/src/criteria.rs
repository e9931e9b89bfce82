//! The criteria of a campaign: pure functions over the columns of a trace's scored window.
//!
//! Every function takes the samples of one window (one value per cycle, period `dt` s) and
//! gives one number in the signal's SI unit; a criterion that is not defined on the window
//! (an empty window, a signal that never settles) is `NaN`, written `null` in JSON.

use serde::{Deserialize, Serialize};

/// One criterion of a campaign file, over the trace columns it names (`node.port.signal`
/// or a named record column).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Criterion {
    /// Root mean square of a signal.
    Rms(String),
    /// Largest absolute value of a signal.
    PeakAbs(String),
    /// Mean of a signal.
    Mean(String),
    /// Largest value of a signal.
    Max(String),
    /// Smallest value of a signal.
    Min(String),
    /// RMS of the difference `a − b` of two signals.
    RmsError(String, String),
    /// Time from the window's start until `signal` stays within `target ± band` (s, band
    /// in the signal's unit); `NaN` when it is outside the band at the window's end.
    SettlingTime {
        /// The signal.
        signal: String,
        /// The value it settles to.
        target: f64,
        /// Half-width of the band around `target`, in the signal's unit.
        band: f64,
    },
    /// ∫ torque·speed dt over the window, J (the energy the load took).
    Energy {
        /// Torque column, N·m.
        torque: String,
        /// Speed column, rad/s.
        speed: String,
    },
    /// Cycles of the window in which the rig's limit tripped (`flags.limit` = 1); 0 when
    /// the trace has no such column.
    LimitTrips,
}

/// The column that marks a cycle in which the rig's limit tripped.
pub const LIMIT_COLUMN: &str = "flags.limit";

impl Criterion {
    /// The trace columns the criterion reads.
    pub fn signals(&self) -> Vec<&str> {
        match self {
            Criterion::Rms(s)
            | Criterion::PeakAbs(s)
            | Criterion::Mean(s)
            | Criterion::Max(s)
            | Criterion::Min(s) => vec![s],
            Criterion::RmsError(a, b) => vec![a, b],
            Criterion::SettlingTime { signal, .. } => vec![signal],
            Criterion::Energy { torque, speed } => vec![torque, speed],
            Criterion::LimitTrips => vec![],
        }
    }

    /// Evaluates the criterion; `col` gives a column's samples of the window (`None`: the
    /// trace has no such column, giving `NaN`), `dt` is the cycle period, s.
    pub fn eval<'a>(&self, col: &dyn Fn(&str) -> Option<&'a [f64]>, dt: f64) -> f64 {
        let one = |s: &str, f: fn(&[f64]) -> f64| col(s).map_or(f64::NAN, f);
        match self {
            Criterion::Rms(s) => one(s, rms),
            Criterion::PeakAbs(s) => one(s, peak_abs),
            Criterion::Mean(s) => one(s, mean),
            Criterion::Max(s) => one(s, max),
            Criterion::Min(s) => one(s, min),
            Criterion::RmsError(a, b) => match (col(a), col(b)) {
                (Some(a), Some(b)) => rms_error(a, b),
                _ => f64::NAN,
            },
            Criterion::SettlingTime {
                signal,
                target,
                band,
            } => col(signal).map_or(f64::NAN, |x| settling_time(x, dt, *target, *band)),
            Criterion::Energy { torque, speed } => match (col(torque), col(speed)) {
                (Some(t), Some(w)) => energy(t, w, dt),
                _ => f64::NAN,
            },
            Criterion::LimitTrips => limit_trips(col(LIMIT_COLUMN)),
        }
    }
}

/// The samples a realtime recorder did not lose (a lost value is `NaN` in the trace).
fn kept(x: &[f64]) -> impl Iterator<Item = f64> + '_ {
    x.iter().copied().filter(|v| !v.is_nan())
}

/// Root mean square, √(Σx²/n), over the samples that are not `NaN`.
pub fn rms(x: &[f64]) -> f64 {
    let (s, n) = kept(x).fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// Largest |x| (`NaN` samples skipped).
pub fn peak_abs(x: &[f64]) -> f64 {
    kept(x).map(f64::abs).reduce(f64::max).unwrap_or(f64::NAN)
}

/// Arithmetic mean (`NaN` samples skipped).
pub fn mean(x: &[f64]) -> f64 {
    let (s, n) = kept(x).fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// Largest value (`NaN` samples skipped).
pub fn max(x: &[f64]) -> f64 {
    kept(x).reduce(f64::max).unwrap_or(f64::NAN)
}

/// Smallest value (`NaN` samples skipped).
pub fn min(x: &[f64]) -> f64 {
    kept(x).reduce(f64::min).unwrap_or(f64::NAN)
}

/// The pairs of samples where neither is `NaN`.
fn pairs<'a>(a: &'a [f64], b: &'a [f64]) -> impl Iterator<Item = (f64, f64)> + 'a {
    a.iter()
        .copied()
        .zip(b.iter().copied())
        .filter(|(x, y)| !x.is_nan() && !y.is_nan())
}

/// RMS of `a − b` over the rows where both are known.
pub fn rms_error(a: &[f64], b: &[f64]) -> f64 {
    let (s, n) = pairs(a, b).fold((0.0, 0usize), |(s, n), (x, y)| {
        (s + (x - y) * (x - y), n + 1)
    });
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// Time (s) from the first sample to the first one after which every sample lies within
/// `target ± band` (`NaN` samples count as inside); `NaN` when the last known sample is
/// outside the band.
pub fn settling_time(x: &[f64], dt: f64, target: f64, band: f64) -> f64 {
    let outside = |v: f64| !v.is_nan() && (v - target).abs() > band;
    let last_known = x.iter().rposition(|v| !v.is_nan());
    match (x.iter().rposition(|&v| outside(v)), last_known) {
        (_, None) => f64::NAN,
        (None, _) => 0.0,
        (Some(i), Some(l)) if i == l => f64::NAN,
        (Some(i), _) => (i + 1) as f64 * dt,
    }
}

/// ∫ torque·speed dt (J), the rectangle rule with one sample per cycle of `dt` s. Rows
/// where either is `NaN` (lost by a realtime recorder) count with the mean power of the
/// others, so that lost rows do not shrink the integral.
pub fn energy(torque: &[f64], speed: &[f64], dt: f64) -> f64 {
    let rows = torque.len().min(speed.len());
    let (s, n) = pairs(torque, speed).fold((0.0, 0usize), |(s, n), (t, w)| (s + t * w, n + 1));
    if n == 0 {
        return if rows == 0 { 0.0 } else { f64::NAN };
    }
    if n == rows {
        s * dt
    } else {
        s / n as f64 * rows as f64 * dt
    }
}

/// Cycles with the limit flag set (`None`: no flag column, 0).
pub fn limit_trips(flags: Option<&[f64]>) -> f64 {
    flags.map_or(0.0, |f| f.iter().filter(|&&v| v >= 0.5).count() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn close(a: f64, b: f64, rel: f64) {
        assert!((a - b).abs() <= rel * b.abs().max(1e-300), "{a} vs {b}");
    }

    #[test]
    fn rms_of_a_sine_is_its_amplitude_over_root_two() {
        let (a, f, dt) = (1.7, 5.0, 1e-3);
        // 10 whole periods.
        let x: Vec<f64> = (0..2000)
            .map(|k| a * (2.0 * PI * f * k as f64 * dt + 0.3).sin())
            .collect();
        close(rms(&x), a / 2f64.sqrt(), 1e-12);
        close(mean(&x) + 1.0, 1.0, 1e-12);
        close(peak_abs(&x), a, 1e-3);
        close(max(&x), a, 1e-3);
        close(min(&x), -a, 1e-3);
        let zero = vec![0.0; x.len()];
        close(rms_error(&x, &zero), a / 2f64.sqrt(), 1e-12);
    }

    #[test]
    fn energy_of_constant_torque_and_speed_is_their_product_times_the_time() {
        let (tq, w, dt, n) = (0.02, 150.0, 1e-3, 3000);
        let e = energy(&vec![tq; n], &vec![w; n], dt);
        close(e, tq * w * n as f64 * dt, 1e-12);
        close(e, 9.0, 1e-12);
    }

    #[test]
    fn settling_time_of_an_exponential_is_minus_tau_ln_band() {
        let (tau, dt, target) = (0.05, 1e-4, 2.0);
        let x: Vec<f64> = (0..20000)
            .map(|k| target * (1.0 - (-(k as f64) * dt / tau).exp()))
            .collect();
        let band = 0.02 * target; // 2 %
        let ts = settling_time(&x, dt, target, band);
        let exact = -tau * (0.02f64).ln();
        assert!((ts - exact).abs() <= dt, "{ts} vs {exact}");
        assert!(settling_time(&x, dt, 5.0, 0.1).is_nan(), "never settles");
        assert_eq!(settling_time(&[2.0; 4], dt, 2.0, 0.1), 0.0);
    }

    #[test]
    fn limit_trips_count_the_flagged_rows() {
        assert_eq!(limit_trips(None), 0.0);
        assert_eq!(limit_trips(Some(&[0.0, 1.0, 1.0, 0.0, 1.0])), 3.0);
    }

    #[test]
    fn lost_samples_are_skipped() {
        let n = f64::NAN;
        assert_eq!(rms(&[3.0, n, -3.0]), 3.0);
        assert_eq!(mean(&[1.0, n, 3.0]), 2.0);
        assert_eq!((max(&[1.0, n]), min(&[n, 1.0])), (1.0, 1.0));
        assert_eq!(energy(&[1.0, n, 2.0], &[1.0, 5.0, 1.0], 0.5), 2.25);
        assert!(rms(&[n, n]).is_nan());
    }

    #[test]
    fn a_missing_column_gives_nan() {
        let c = Criterion::Rms("x".into());
        assert!(c.eval(&|_| None, 1e-3).is_nan());
        let x = [3.0, -3.0];
        assert_eq!(c.eval(&|_| Some(&x[..]), 1e-3), 3.0);
    }
}
