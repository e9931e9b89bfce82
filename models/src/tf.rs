//! Transfer functions of the rig, computed from the parameters (paper eq. 6 and relatives),
//! Bode evaluation, and zero-order-hold discretisation for comparison with sampled runs.
//!
//! Voltage drive, actuator speed ω1 over motor terminal voltage U, with the far side a linear
//! load (J_L, B_L) on a shaft (K_s, c). With `Z1 = J s² + B s + S`, `Z2 = J_L s² + B_L s + S`,
//! `S = c s + K_s`, and `Z1 Z2 − S² = s·P(s)`:
//!
//! `ω1/U = Kt Z2 / ((L s + R) P + Kt Ke Z2)` — fourth order; with L = 0 and c = 0 it is the
//! third-order eq. 6 of the paper, coefficient by coefficient.

use crate::motor::MotorParams;
use nalgebra::DMatrix;
use std::f64::consts::PI;

/// Complex number (num-complex, re-exported by nalgebra).
pub type Complex = nalgebra::Complex<f64>;

/// Polynomial product (coefficients highest power first).
pub fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    if a.is_empty() || b.is_empty() {
        return vec![];
    }
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

/// Polynomial sum (coefficients highest power first).
pub fn poly_add(a: &[f64], b: &[f64]) -> Vec<f64> {
    let n = a.len().max(b.len());
    let mut out = vec![0.0; n];
    for (k, x) in a.iter().rev().enumerate() {
        out[n - 1 - k] += x;
    }
    for (k, x) in b.iter().rev().enumerate() {
        out[n - 1 - k] += x;
    }
    out
}

/// Polynomial times a scalar.
pub fn poly_scale(a: &[f64], k: f64) -> Vec<f64> {
    a.iter().map(|x| x * k).collect()
}

/// Complex evaluation (Horner) of a real polynomial.
pub fn poly_eval(p: &[f64], s: Complex) -> Complex {
    p.iter().fold(Complex::new(0.0, 0.0), |acc, &c| acc * s + c)
}

/// Derivative of a polynomial.
pub fn poly_deriv(p: &[f64]) -> Vec<f64> {
    let n = p.len();
    if n <= 1 {
        return vec![0.0];
    }
    p[..n - 1]
        .iter()
        .enumerate()
        .map(|(k, c)| c * (n - 1 - k) as f64)
        .collect()
}

fn trim(p: &[f64]) -> Vec<f64> {
    let first = p
        .iter()
        .position(|&c| c != 0.0)
        .unwrap_or(p.len().saturating_sub(1));
    p[first..].to_vec()
}

/// Complex roots of a real polynomial (companion-matrix eigenvalues after frequency scaling,
/// polished by Newton iterations).
pub fn poly_roots(p: &[f64]) -> Vec<Complex> {
    let p = trim(p);
    let n = p.len().saturating_sub(1);
    if n == 0 {
        return vec![];
    }
    // Scale s = σ x so that the coefficients are balanced.
    let a0 = p[n].abs();
    let an = p[0].abs();
    let sigma = if a0 > 0.0 {
        (a0 / an).powf(1.0 / n as f64)
    } else {
        1.0
    };
    let q: Vec<f64> = p
        .iter()
        .enumerate()
        .map(|(k, c)| c / (p[0] * sigma.powi(k as i32)))
        .collect();
    let mut m = DMatrix::<f64>::zeros(n, n);
    for k in 0..n {
        m[(0, k)] = -q[k + 1];
        if k + 1 < n {
            m[(k + 1, k)] = 1.0;
        }
    }
    let d = poly_deriv(&p);
    m.complex_eigenvalues()
        .iter()
        .map(|&x| {
            let mut s = x * sigma;
            for _ in 0..4 {
                let f = poly_eval(&p, s);
                let df = poly_eval(&d, s);
                if df.norm() == 0.0 {
                    break;
                }
                let next = s - f / df;
                if !next.re.is_finite() || !next.im.is_finite() {
                    break;
                }
                s = next;
            }
            s
        })
        .collect()
}

/// A continuous transfer function `num(s)/den(s)`, coefficients highest power first.
#[derive(Clone, Debug, PartialEq)]
pub struct TransferFunction {
    /// Numerator coefficients.
    pub num: Vec<f64>,
    /// Denominator coefficients.
    pub den: Vec<f64>,
}

impl TransferFunction {
    /// From coefficients (highest power of s first).
    pub fn new(num: Vec<f64>, den: Vec<f64>) -> Self {
        TransferFunction { num, den }
    }

    /// G(s) at complex `s` (rad/s).
    pub fn eval(&self, s: Complex) -> Complex {
        poly_eval(&self.num, s) / poly_eval(&self.den, s)
    }

    /// G(j 2π f) at frequency `f_hz` (Hz).
    pub fn response(&self, f_hz: f64) -> Complex {
        self.eval(Complex::new(0.0, 2.0 * PI * f_hz))
    }

    /// Bode point at `f_hz` (Hz): (|G|, phase in degrees in (−180, 180]).
    pub fn bode(&self, f_hz: f64) -> (f64, f64) {
        let g = self.response(f_hz);
        (g.norm(), g.arg().to_degrees())
    }

    /// Static gain G(0).
    pub fn dc_gain(&self) -> f64 {
        self.num.last().copied().unwrap_or(0.0) / self.den.last().copied().unwrap_or(f64::NAN)
    }

    /// Poles (roots of the denominator), rad/s.
    pub fn poles(&self) -> Vec<Complex> {
        poly_roots(&self.den)
    }

    /// Order (degree of the denominator).
    pub fn order(&self) -> usize {
        trim(&self.den).len() - 1
    }

    /// The same function times `k`.
    pub fn scaled(&self, k: f64) -> Self {
        TransferFunction::new(poly_scale(&self.num, k), self.den.clone())
    }
}

/// ω1/U of actuator + shaft (stiffness `ks` N·m/rad, damping `damping` N·m·s/rad) + linear
/// load (`load_j` kg·m², `load_b` N·m·s/rad), voltage drive, keeping the inductance L:
/// fourth order in s (third when L = 0). Units (rad/s)/V.
pub fn fourth_order(
    actuator: &MotorParams,
    ks: f64,
    damping: f64,
    load_j: f64,
    load_b: f64,
) -> TransferFunction {
    let m = actuator;
    let s_poly = [damping, ks];
    let z1 = poly_add(&[m.j, m.b, 0.0], &s_poly);
    let z2 = poly_add(&[load_j, load_b, 0.0], &s_poly);
    let sp = poly_add(
        &poly_mul(&z1, &z2),
        &poly_scale(&poly_mul(&s_poly, &s_poly), -1.0),
    );
    // sp has a zero constant term: P = sp / s.
    let p = sp[..sp.len() - 1].to_vec();
    let den = poly_add(&poly_mul(&[m.l, m.r], &p), &poly_scale(&z2, m.kt * m.ke));
    TransferFunction::new(trim(&poly_scale(&z2, m.kt)), trim(&den))
}

/// Paper eq. 6: ω(s)/U(s) of actuator + flexible shaft (`ks`, no damping) + linear load,
/// inductance neglected; third order; (rad/s)/V.
pub fn paper_eq6(actuator: &MotorParams, ks: f64, load_j: f64, load_b: f64) -> TransferFunction {
    let (r, k, j, b) = (actuator.r, actuator.kt, actuator.j, actuator.b);
    let ke = actuator.ke;
    // Written as in the paper (with K² → Kt·Ke).
    let num = vec![load_j * k, load_b * k, k * ks];
    let den = vec![
        r * j * load_j,
        r * j * load_b + r * load_j * b + k * ke * load_j,
        r * j * ks + r * b * load_b + r * load_j * ks + k * ke * load_b,
        r * b * ks + r * load_b * ks + k * ke * ks,
    ];
    TransferFunction::new(num, den)
}

/// Rigid-shaft reduction: ω/U = Kt / ((L s + R)(J_t s + B_t) + Kt Ke) with
/// J_t = J + `load_j`, B_t = B + `load_b`; (rad/s)/V.
pub fn rigid(actuator: &MotorParams, load_j: f64, load_b: f64) -> TransferFunction {
    let m = actuator;
    let den = poly_add(
        &poly_mul(&[m.l, m.r], &[m.j + load_j, m.b + load_b]),
        &[m.kt * m.ke],
    );
    TransferFunction::new(vec![m.kt], trim(&den))
}

/// Current drive: ω1/I = Kt Z2 / P (shaft `ks`, `damping`, linear load); (rad/s)/A.
/// For a rigid shaft use [`rigid_current`].
pub fn current_drive(
    actuator: &MotorParams,
    ks: f64,
    damping: f64,
    load_j: f64,
    load_b: f64,
) -> TransferFunction {
    let m = actuator;
    let s_poly = [damping, ks];
    let z1 = poly_add(&[m.j, m.b, 0.0], &s_poly);
    let z2 = poly_add(&[load_j, load_b, 0.0], &s_poly);
    let sp = poly_add(
        &poly_mul(&z1, &z2),
        &poly_scale(&poly_mul(&s_poly, &s_poly), -1.0),
    );
    let p = sp[..sp.len() - 1].to_vec();
    TransferFunction::new(trim(&poly_scale(&z2, m.kt)), trim(&p))
}

/// Rigid current drive: ω/I = Kt / (J_t s + B_t); (rad/s)/A.
pub fn rigid_current(actuator: &MotorParams, load_j: f64, load_b: f64) -> TransferFunction {
    TransferFunction::new(
        vec![actuator.kt],
        vec![actuator.j + load_j, actuator.b + load_b],
    )
}

/// A discrete transfer function in z (coefficients highest power first) with sample time `dt` (s).
#[derive(Clone, Debug, PartialEq)]
pub struct DiscreteTransferFunction {
    /// Numerator coefficients in z.
    pub num: Vec<f64>,
    /// Denominator coefficients in z.
    pub den: Vec<f64>,
    /// Sample time, s.
    pub dt: f64,
}

impl DiscreteTransferFunction {
    /// H(z) at complex `z`.
    pub fn eval(&self, z: Complex) -> Complex {
        poly_eval(&self.num, z) / poly_eval(&self.den, z)
    }

    /// H(e^{j 2π f dt}) at `f_hz` (Hz).
    pub fn response(&self, f_hz: f64) -> Complex {
        self.eval(Complex::from_polar(1.0, 2.0 * PI * f_hz * self.dt))
    }

    /// Bode point at `f_hz` (Hz): (|H|, phase in degrees).
    pub fn bode(&self, f_hz: f64) -> (f64, f64) {
        let h = self.response(f_hz);
        (h.norm(), h.arg().to_degrees())
    }
}

/// Zero-order-hold discretisation `H(z) = (1 − z⁻¹) Z{G(s)/s}` with sample time `dt` (s),
/// computed exactly from the poles p_k and residues of G: `H(z) = G(0) + (z − 1) Σ r_k / (z − e^{p_k dt})`,
/// `r_k = num(p_k) / (p_k den'(p_k))`. Requires a proper G with distinct, non-zero poles.
pub fn zoh_discretize(g: &TransferFunction, dt: f64) -> Result<DiscreteTransferFunction, String> {
    let num = trim(&g.num);
    let den = trim(&g.den);
    if num.len() > den.len() {
        return Err("the transfer function must be proper".into());
    }
    let poles = poly_roots(&den);
    let scale = poles
        .iter()
        .map(|p| p.norm())
        .fold(0.0, f64::max)
        .max(1e-300);
    for (a, p) in poles.iter().enumerate() {
        if p.norm() <= 1e-12 * scale {
            return Err("a pole at s = 0 (integrator) is not supported".into());
        }
        for q in poles.iter().skip(a + 1) {
            if (p - q).norm() <= 1e-9 * scale {
                return Err("repeated poles are not supported".into());
            }
        }
    }
    let dd = poly_deriv(&den);
    let g0 = g.dc_gain();
    let zk: Vec<Complex> = poles.iter().map(|p| (p * dt).exp()).collect();
    let rk: Vec<Complex> = poles
        .iter()
        .map(|&p| poly_eval(&num, p) / (p * poly_eval(&dd, p)))
        .collect();
    // den_z = Π (z − z_k); num_z = G(0)·den_z + Σ r_k (z − 1) Π_{j≠k} (z − z_j).
    let cmul = |a: &[Complex], b: &[Complex]| -> Vec<Complex> {
        let mut out = vec![Complex::new(0.0, 0.0); a.len() + b.len() - 1];
        for (i, x) in a.iter().enumerate() {
            for (j, y) in b.iter().enumerate() {
                out[i + j] += x * y;
            }
        }
        out
    };
    let one = Complex::new(1.0, 0.0);
    let mut den_z = vec![one];
    for z in &zk {
        den_z = cmul(&den_z, &[one, -z]);
    }
    let mut num_z: Vec<Complex> = den_z.iter().map(|c| c * g0).collect();
    for (k, r) in rk.iter().enumerate() {
        let mut term = vec![*r];
        term = cmul(&term, &[one, -one]);
        for (j, z) in zk.iter().enumerate() {
            if j != k {
                term = cmul(&term, &[one, -z]);
            }
        }
        let off = num_z.len() - term.len();
        for (i, c) in term.iter().enumerate() {
            num_z[off + i] += c;
        }
    }
    Ok(DiscreteTransferFunction {
        num: num_z.iter().map(|c| c.re).collect(),
        den: den_z.iter().map(|c| c.re).collect(),
        dt,
    })
}
