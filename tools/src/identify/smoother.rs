//! The non-causal smoother: speed and acceleration from the encoder angle, offline (the
//! future samples are known, so no lag is paid for the noise reduction).
//!
//! The angle is low-passed by a second-order Butterworth run forwards and backwards
//! (zero phase; magnitude `1/(1 + (f/f_d)⁴)`, with `f_d` set so that the −3 dB point is the
//! requested cut-off), the ends padded by odd reflection so that a constant speed passes
//! through untouched. Speed and acceleration are central differences of the smoothed angle:
//! `ω_k = (θ_{k+1} − θ_{k−1})/2T`, `α_k = (θ_{k+1} − 2θ_k + θ_{k−1})/T²`. The second
//! difference is the triangle-weighted mean of α over `[t_{k−1}, t_{k+1}]`; under a
//! zero-order-held torque that is exactly the mean of the two held values around `t_k`
//! (see [`super::timing`]).
//!
//! Encoder quantisation (uniform error of `q/√12` rms) reaches the acceleration as white
//! noise shaped by `ω⁴` below the cut-off: ≈ `(q/√12)·(2π f_c)²·√(2 f_c T)/√5` rms.

use std::f64::consts::PI;

/// Smoothed angle (rad), speed (rad/s) and acceleration (rad/s²) at the sample times.
#[derive(Debug, Clone, PartialEq)]
pub struct Kinematics {
    /// Smoothed angle, rad.
    pub theta: Vec<f64>,
    /// Speed, rad/s.
    pub omega: Vec<f64>,
    /// Acceleration, rad/s².
    pub alpha: Vec<f64>,
}

/// A biquad section `(b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
}

impl Biquad {
    /// Second-order Butterworth low-pass of −3 dB frequency `fc` (Hz) at period `dt` (s),
    /// bilinear transform with pre-warping.
    fn butterworth(fc: f64, dt: f64) -> Biquad {
        let k = (PI * fc * dt).tan();
        let q = std::f64::consts::FRAC_1_SQRT_2;
        let norm = 1.0 / (1.0 + k / q + k * k);
        let b0 = k * k * norm;
        Biquad {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm],
        }
    }

    /// Runs the filter over `x`, starting from the steady state of a constant `x[0]`.
    fn run(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let mut z2 = (b2 - a2) * x0;
        let mut z1 = (b1 - a1) * x0 + z2;
        for v in x.iter_mut() {
            let u = *v;
            let y = b0 * u + z1;
            z1 = b1 * u - a1 * y + z2;
            z2 = b2 * u - a2 * y;
            *v = y;
        }
    }
}

/// Zero-phase low-pass of `x` sampled every `dt` s with −3 dB at `cutoff_hz`; returns a
/// copy of `x` when the cut-off is at or above 0.45 of the sampling rate (nothing to do).
pub fn zero_phase_lowpass(x: &[f64], cutoff_hz: f64, dt: f64) -> Vec<f64> {
    let n = x.len();
    if n < 3 || cutoff_hz.is_nan() || cutoff_hz <= 0.0 || cutoff_hz * dt >= 0.45 {
        return x.to_vec();
    }
    // Forward-backward squares the magnitude: |H|² = 1/(1 + (f/f_d)⁴) is −3 dB where
    // (f/f_d)⁴ = √2 − 1.
    let fd = (cutoff_hz / (2f64.sqrt() - 1.0).powf(0.25)).min(0.49 / dt);
    let f = Biquad::butterworth(fd, dt);
    let pad = ((4.0 / (cutoff_hz * dt)).ceil() as usize).min(n - 1);
    let mut buf = Vec::with_capacity(n + 2 * pad);
    for k in (1..=pad).rev() {
        buf.push(2.0 * x[0] - x[k]);
    }
    buf.extend_from_slice(x);
    for k in 1..=pad {
        buf.push(2.0 * x[n - 1] - x[n - 1 - k]);
    }
    f.run(&mut buf);
    buf.reverse();
    f.run(&mut buf);
    buf.reverse();
    buf[pad..pad + n].to_vec()
}

/// Central first and second differences of `theta` (rad) at period `dt`: speed and
/// acceleration at every sample (the end samples copy their neighbours).
pub fn differences(theta: &[f64], dt: f64) -> (Vec<f64>, Vec<f64>) {
    let n = theta.len();
    let mut w = vec![0.0; n];
    let mut a = vec![0.0; n];
    if n < 3 {
        return (w, a);
    }
    for k in 1..n - 1 {
        w[k] = (theta[k + 1] - theta[k - 1]) / (2.0 * dt);
        a[k] = (theta[k + 1] - 2.0 * theta[k] + theta[k - 1]) / (dt * dt);
    }
    w[0] = w[1];
    w[n - 1] = w[n - 2];
    a[0] = a[1];
    a[n - 1] = a[n - 2];
    (w, a)
}

/// The kinematics of an angle record: smoothed at `cutoff_hz`, then differenced.
pub fn kinematics(theta: &[f64], dt: f64, cutoff_hz: f64) -> Kinematics {
    let theta = zero_phase_lowpass(theta, cutoff_hz, dt);
    let (omega, alpha) = differences(&theta, dt);
    Kinematics {
        theta,
        omega,
        alpha,
    }
}

/// Samples at either end of a record spoilt by the filter's start-up: ≈ 2 time constants.
pub fn edge_samples(cutoff_hz: f64, dt: f64) -> usize {
    if cutoff_hz * dt >= 0.45 {
        2
    } else {
        ((2.0 / (cutoff_hz * dt)).ceil() as usize).max(2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lowpass_gain_is_minus_3_db_at_cutoff_and_zero_phase() {
        let dt = 1e-3;
        let n = 20_000;
        for (f, expect) in [(2.0, 1.0), (40.0, std::f64::consts::FRAC_1_SQRT_2)] {
            let x: Vec<f64> = (0..n)
                .map(|k| (2.0 * PI * f * k as f64 * dt).sin())
                .collect();
            let y = zero_phase_lowpass(&x, 40.0, dt);
            // Middle part: in phase (correlation with the input) with gain `expect`.
            let m = n / 4..3 * n / 4;
            let (xy, xx) = m
                .clone()
                .fold((0.0, 0.0), |(a, b), k| (a + x[k] * y[k], b + x[k] * x[k]));
            let gain = xy / xx;
            // Tolerances: bilinear warping at 40 Hz of 1 kHz is 0.5 %; phase exactly zero
            // means the residual y − gain·x carries no quadrature part (< 0.1 %).
            assert!((gain / expect - 1.0).abs() < 5e-3, "{f} Hz: gain {gain}");
            let res: f64 = m.clone().map(|k| (y[k] - gain * x[k]).powi(2)).sum::<f64>();
            assert!(res / xx < 1e-6, "{f} Hz: quadrature {}", res / xx);
        }
    }

    #[test]
    fn constant_speed_and_parabola_pass_exactly() {
        let dt = 1e-3;
        let th: Vec<f64> = (0..3000).map(|k| 0.5 + 120.0 * k as f64 * dt).collect();
        let k = kinematics(&th, dt, 20.0);
        for i in 1..th.len() - 1 {
            assert!((k.omega[i] - 120.0).abs() < 1e-6, "{i}: {}", k.omega[i]);
            assert!(k.alpha[i].abs() < 1e-3);
        }
        // θ = ½ a t²: second difference is exact; the filter leaves a quadratic alone far
        // from the ends (within its 2/fc start-up at each end).
        let a = 300.0;
        let th: Vec<f64> = (0..3000)
            .map(|k| 0.5 * a * (k as f64 * dt).powi(2))
            .collect();
        let k = kinematics(&th, dt, 20.0);
        let e = edge_samples(20.0, dt);
        for i in e..th.len() - e {
            assert!((k.alpha[i] / a - 1.0).abs() < 1e-3, "{i}: {}", k.alpha[i]);
        }
    }

    #[test]
    fn quantised_angle_gives_speed_within_the_predicted_noise() {
        // 2000 counts/rev at 50 rad/s plus a slow sine: the speed error after smoothing at
        // 20 Hz is far below the raw ±q/T = 3.1 rad/s of a plain difference.
        let (dt, q) = (1e-3, 2.0 * PI / 2000.0);
        let n = 10_000;
        let truth = |t: f64| 50.0 * t + 0.5 * (2.0 * PI * 2.0 * t).sin();
        let th: Vec<f64> = (0..n)
            .map(|k| (truth(k as f64 * dt) / q).floor() * q)
            .collect();
        let k = kinematics(&th, dt, 20.0);
        let e = edge_samples(20.0, dt);
        let mut err2 = 0.0;
        for i in e..n - e {
            let t = i as f64 * dt;
            let w = 50.0 + 0.5 * 2.0 * PI * 2.0 * (2.0 * PI * 2.0 * t).cos();
            err2 += (k.omega[i] - w).powi(2);
        }
        let rms = (err2 / (n - 2 * e) as f64).sqrt();
        // Predicted: (q/√12)·2π f_c·√(2 f_c T)/√3 ≈ 0.07 rad/s; allow 3× for the shape.
        assert!(rms < 0.2, "speed rms error {rms}");
    }
}
