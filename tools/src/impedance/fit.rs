//! The measurement: each excited line by a joint least-squares fit of all lines plus an
//! offset and a linear drift, the impedance per line, and its error against the target.
//! Finding the lines when they are not given is [`super::lines`].

use std::f64::consts::PI;

use rustfft::num_complex::Complex;
use serde::Serialize;

/// The measured impedance at one excited frequency.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImpedancePoint {
    /// Excited frequency (Hz).
    pub freq_hz: f64,
    /// Real part of Z: the emulated damping (N·m·s/rad).
    pub re: f64,
    /// Imaginary part of Z (N·m·s/rad); J_L·ω for a pure inertia.
    pub im: f64,
    /// |Z| (N·m·s/rad).
    pub magnitude: f64,
    /// ∠Z (degrees).
    pub phase_deg: f64,
    /// Amplitude of the torque line (N·m).
    pub torque_amplitude: f64,
    /// Amplitude of the speed line (rad/s).
    pub speed_amplitude: f64,
}

/// How one measured point compares with the target `J_L·jω + B_L`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FidelityPoint {
    /// Frequency (Hz).
    pub freq_hz: f64,
    /// |Z_target| (N·m·s/rad).
    pub target_magnitude: f64,
    /// ∠Z_target (degrees).
    pub target_phase_deg: f64,
    /// 100·(|Z| − |Z_target|)/|Z_target| (%).
    pub magnitude_error_pct: f64,
    /// ∠Z − ∠Z_target wrapped to (−180, 180] (degrees).
    pub phase_error_deg: f64,
    /// True when both errors are within the limits.
    pub within: bool,
}

/// Fidelity of an emulated impedance: per-point errors and the bandwidth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImpedanceFidelity {
    /// Target inertia J_L (kg·m²).
    pub jl: f64,
    /// Target damping B_L (N·m·s/rad).
    pub bl: f64,
    /// Magnitude error limit (%).
    pub max_magnitude_error_pct: f64,
    /// Phase error limit (degrees).
    pub max_phase_error_deg: f64,
    /// Per-point errors, by increasing frequency.
    pub points: Vec<FidelityPoint>,
    /// Highest frequency (Hz) below the first point outside the limits; the top of the
    /// band when every point is within, 0 when the lowest already fails.
    pub bandwidth_hz: f64,
    /// Frequency (Hz) of the first point outside the limits, if any.
    pub first_failure_hz: Option<f64>,
    /// Least-squares inertia Σω·Im Z / Σω² of the points within the bandwidth (of all
    /// points when none is) (kg·m²).
    pub fitted_jl: f64,
    /// Mean real part of the same points (N·m·s/rad).
    pub fitted_bl: f64,
}

/// Complex amplitudes `C_k` (so that `y ≈ Re(C_k e^{jω_k t})`) of the lines `freqs_hz` in
/// each of `signals`, from one least-squares fit with an offset and a linear drift (the
/// models crate's fit, [`hil_models::fidelity::line_amplitudes`]).
pub use hil_models::fidelity::line_amplitudes;

/// Lower Cholesky factor of the symmetric `p`×`p` matrix `a` (row-major); `None` unless
/// it is positive definite.
pub(super) fn cholesky(a: &[f64], p: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; p * p];
    for i in 0..p {
        for j in 0..=i {
            let s: f64 = a[i * p + j] - (0..j).map(|k| l[i * p + k] * l[j * p + k]).sum::<f64>();
            if i == j {
                if s.is_nan() || s <= 0.0 || s.is_infinite() {
                    return None;
                }
                l[i * p + i] = s.sqrt();
            } else {
                l[i * p + j] = s / l[j * p + j];
            }
        }
    }
    Some(l)
}

/// Solves `L Lᵀ x = b` for the factor `l` of [`cholesky`].
pub(super) fn cholesky_solve(l: &[f64], p: usize, b: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; p];
    for i in 0..p {
        y[i] = (b[i] - (0..i).map(|k| l[i * p + k] * y[k]).sum::<f64>()) / l[i * p + i];
    }
    let mut x = vec![0.0; p];
    for i in (0..p).rev() {
        x[i] = (y[i] - (i + 1..p).map(|k| l[k * p + i] * x[k]).sum::<f64>()) / l[i * p + i];
    }
    x
}

/// The emulated impedance `Z = T/Ω − (J₁·jω + B₁)` at each frequency `freqs_hz` (Hz), from
/// samples of time `t` (s), actuator torque (N·m) and speed (rad/s); `j1` (kg·m²) and `b1`
/// (N·m·s/rad) are the actuator's own rotor. Use the settled part of the record only.
pub fn impedance(
    t: &[f64],
    torque: &[f64],
    speed: &[f64],
    freqs_hz: &[f64],
    j1: f64,
    b1: f64,
) -> Vec<ImpedancePoint> {
    let amps = line_amplitudes(t, &[torque, speed], freqs_hz);
    freqs_hz
        .iter()
        .enumerate()
        .map(|(k, &f)| {
            let (tq, sp) = (amps[0][k], amps[1][k]);
            let w = 2.0 * PI * f;
            let z = tq / sp - Complex::new(b1, j1 * w);
            ImpedancePoint {
                freq_hz: f,
                re: z.re,
                im: z.im,
                magnitude: z.norm(),
                phase_deg: z.arg().to_degrees(),
                torque_amplitude: tq.norm(),
                speed_amplitude: sp.norm(),
            }
        })
        .collect()
}

/// Errors of `points` against the target `J_L·jω + B_L` (`jl` in kg·m², `bl` in N·m·s/rad)
/// with the default limits of 10 % and 10°, and the bandwidth.
pub fn fidelity(points: &[ImpedancePoint], jl: f64, bl: f64) -> ImpedanceFidelity {
    fidelity_with_limits(points, jl, bl, 10.0, 10.0)
}

/// [`fidelity`] with explicit limits: magnitude error in %, phase error in degrees.
pub fn fidelity_with_limits(
    points: &[ImpedancePoint],
    jl: f64,
    bl: f64,
    max_mag_pct: f64,
    max_phase_deg: f64,
) -> ImpedanceFidelity {
    let mut sorted: Vec<&ImpedancePoint> = points.iter().collect();
    sorted.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
    let mut out = Vec::new();
    let (mut bandwidth, mut first_failure) = (0.0, None);
    for p in &sorted {
        let target = Complex::new(bl, jl * 2.0 * PI * p.freq_hz);
        let z = Complex::new(p.re, p.im);
        let mag_err = 100.0 * (z.norm() - target.norm()) / target.norm();
        let mut dphi = (z.arg() - target.arg()).to_degrees();
        while dphi > 180.0 {
            dphi -= 360.0;
        }
        while dphi <= -180.0 {
            dphi += 360.0;
        }
        let within = mag_err.abs() <= max_mag_pct && dphi.abs() <= max_phase_deg;
        if first_failure.is_none() {
            if within {
                bandwidth = p.freq_hz;
            } else {
                first_failure = Some(p.freq_hz);
            }
        }
        out.push(FidelityPoint {
            freq_hz: p.freq_hz,
            target_magnitude: target.norm(),
            target_phase_deg: target.arg().to_degrees(),
            magnitude_error_pct: mag_err,
            phase_error_deg: dphi,
            within,
        });
    }
    let passing = out.iter().take_while(|q| q.within).count();
    let fit = if passing > 0 {
        &sorted[..passing]
    } else {
        &sorted[..]
    };
    let ws: Vec<f64> = fit.iter().map(|p| 2.0 * PI * p.freq_hz).collect();
    let fitted_jl = fit.iter().zip(&ws).map(|(p, w)| w * p.im).sum::<f64>()
        / ws.iter().map(|w| w * w).sum::<f64>();
    let fitted_bl = fit.iter().map(|p| p.re).sum::<f64>() / fit.len() as f64;
    ImpedanceFidelity {
        jl,
        bl,
        max_magnitude_error_pct: max_mag_pct,
        max_phase_error_deg: max_phase_deg,
        points: out,
        bandwidth_hz: bandwidth,
        first_failure_hz: first_failure,
        fitted_jl,
        fitted_bl,
    }
}
