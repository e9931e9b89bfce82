//! A figure with its standard uncertainty, and the arithmetic the estimators need on it.

use serde::Serialize;

/// A value with its standard uncertainty (1σ), in the unit of the quantity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Value {
    /// Best estimate.
    pub value: f64,
    /// Standard uncertainty (1σ), ≥ 0.
    pub std: f64,
}

impl Value {
    /// `value ± std`.
    pub fn new(value: f64, std: f64) -> Value {
        Value {
            value,
            std: std.abs(),
        }
    }

    /// `std / |value|` (infinite for a zero value).
    pub fn rel_std(&self) -> f64 {
        if self.value == 0.0 {
            f64::INFINITY
        } else {
            self.std / self.value.abs()
        }
    }

    /// This value minus an exactly known `prior` (the uncertainty is unchanged).
    pub fn minus(self, prior: f64) -> Value {
        Value::new(self.value - prior, self.std)
    }

    /// Sum of two independent values.
    pub fn plus(self, o: Value) -> Value {
        Value::new(self.value + o.value, self.std.hypot(o.std))
    }

    /// True when both are finite.
    pub fn is_finite(&self) -> bool {
        self.value.is_finite() && self.std.is_finite()
    }

    /// Whether `self` and `o` agree within `k` combined standard uncertainties plus a
    /// relative allowance `rel` of the larger magnitude (for model differences).
    pub fn agrees(&self, o: &Value, k: f64, rel: f64) -> bool {
        let d = (self.value - o.value).abs();
        d <= k * self.std.hypot(o.std) + rel * self.value.abs().max(o.value.abs())
    }
}

/// Mean and standard deviation (n − 1) of `x`; (NaN, NaN) when empty.
pub fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let m = x.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (m, 0.0);
    }
    let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64;
    (m, v.sqrt())
}

/// Median of `x` (NaN when empty).
pub fn median(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_and_agreement() {
        let a = Value::new(10.0, 0.3);
        let b = Value::new(-2.0, 0.4);
        let s = a.plus(b);
        assert_eq!(s.value, 8.0);
        assert!((s.std - 0.5).abs() < 1e-12);
        assert_eq!(a.minus(4.0), Value::new(6.0, 0.3));
        assert!((a.rel_std() - 0.03).abs() < 1e-12);
        assert!(a.agrees(&Value::new(11.0, 0.4), 2.0, 0.0));
        assert!(!a.agrees(&Value::new(12.0, 0.4), 2.0, 0.0));
        assert!(a.agrees(&Value::new(12.0, 0.4), 2.0, 0.1));
        assert_eq!(mean_std(&[1.0, 2.0, 3.0]), (2.0, 1.0));
        assert_eq!(median(&[3.0, 1.0, 2.0, 10.0]), 2.5);
    }
}
