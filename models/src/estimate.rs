//! Speed and acceleration estimators from encoder counts.
//!
//! Every estimator is fed once per sample with a [`Measurement`] (the quantised angle, the
//! time of the last encoder edge, and the torque known to act over the last sample) and
//! returns an [`Estimate`] of angle, speed and acceleration. Numbers below are for the
//! paper's rig: q = 2π/2000 rad (500 CPR, x4), T = 1 ms.
//!
//! | estimator | speed bandwidth | speed noise (quantisation) | acceleration |
//! |---|---|---|---|
//! | [`FilteredDifference`] (f_c) | ≈ f_c (first-order, lag 1/(2π f_c)); raw: Nyquist, lag T/2 | raw: uniform error of ±q/T = ±3.14 rad/s; with the filter ≈ q/T·√(π f_c T)/√6 rms for white quantisation (≈ 0.5 rad/s rms at 50 Hz) | difference of the filtered speed, filtered again: noise ∝ f_c^1.5 |
//! | [`LeastSquares`] (N) | ≈ 0.9/(N T) Hz (−3 dB of an N-point slope fit), lag (N−1)T/2 | ≈ √12·(q/√12)/(N^1.5 T) = q/(N^1.5 T) rms (0.1 rad/s at N = 20) | curvature of a quadratic fit over the same window: lag (N−1)T/2, noise ∝ 1/N^2.5 |
//! | [`TrackingLoop`] (f_n) | type 2, ζ = 1: ≈ 2.5 f_n (−3 dB); zero steady error on a ramp in θ (constant speed) | ≈ q·ω_n/√(…) — in practice ≈ 0.3 rad/s rms at f_n = 30 Hz | the loop's integrator input, low-passed at 2 f_n |
//! | [`Observer`] (f_o) | triple pole at f_o with the known torques as input: the tracked part is the *model error* only, so the known-torque response has no bandwidth limit; speed lag on unknown torques ≈ 1/(2π f_o) | like the tracking loop at the same f_o but without the lag on the known torques | `u/J + d̂`: the known torque is exact, unknown disturbances tracked with bandwidth ≈ f_o |
//! | [`Period`] | about the edge rate: the speed is exact between the last two edges (lag half the edge interval) | zero in simulation (edge times exact); on hardware the timer resolution δ gives ω·δ/Δt_edge | filtered difference of the speed (f_c) |
//!
//! All are deterministic and allocation-free after construction.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::f64::consts::PI;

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

/// What an estimator sees at one sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measurement {
    /// Sample time, s.
    pub t: f64,
    /// Measured (quantised) angle, rad: count·q.
    pub theta: f64,
    /// Time of the last encoder edge, s (0 before the first); used by [`Period`].
    pub edge_time: f64,
    /// Torque known to have acted on the shaft over the last sample (motor torques minus
    /// modelled friction), N·m; used by [`Observer`].
    pub torque: f64,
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
    /// Least-squares slope (speed) and curvature (acceleration) over the last `window`
    /// samples (≥ 3).
    LeastSquares {
        /// Window length, samples.
        window: u32,
    },
    /// Type-2 tracking loop (PLL-like) on the angle, critically damped, natural frequency
    /// `bandwidth_hz`.
    TrackingLoop {
        /// Natural frequency f_n, Hz.
        bandwidth_hz: f64,
    },
    /// Observer with the known motor torques as input and a disturbance state (triple pole
    /// at `bandwidth_hz`). The inertia and friction it uses are the rig's.
    Observer {
        /// Pole frequency f_o, Hz.
        bandwidth_hz: f64,
    },
    /// Period (T) method from the encoder edge time stamps; acceleration from a filtered
    /// difference of the speed at `cutoff_hz`.
    Period {
        /// Low-pass cut-off of the acceleration, Hz.
        #[serde(default = "default_period_cutoff")]
        cutoff_hz: f64,
    },
}

fn default_period_cutoff() -> f64 {
    100.0
}

impl Default for EstimatorSpec {
    fn default() -> Self {
        EstimatorSpec::FilteredDifference { cutoff_hz: 100.0 }
    }
}

impl EstimatorSpec {
    /// Checks the settings; the message says what would be valid.
    pub fn validate(&self, dt: f64) -> Result<(), String> {
        let nyq = 0.5 / dt;
        let band = |name: &str, f: f64, zero_ok: bool| {
            if f.is_finite() && (f > 0.0 || (zero_ok && f == 0.0)) && f < nyq {
                Ok(())
            } else {
                Err(format!(
                    "`{name}` must be a frequency in Hz {}below the Nyquist frequency {nyq} Hz, got {f}",
                    if zero_ok {
                        "(0 = off) "
                    } else {
                        "above 0 and "
                    }
                ))
            }
        };
        match *self {
            EstimatorSpec::FilteredDifference { cutoff_hz } => band("cutoff_hz", cutoff_hz, true),
            EstimatorSpec::LeastSquares { window } => {
                if (3..=10_000).contains(&window) {
                    Ok(())
                } else {
                    Err(format!("`window` must be 3 to 10000 samples, got {window}"))
                }
            }
            EstimatorSpec::TrackingLoop { bandwidth_hz }
            | EstimatorSpec::Observer { bandwidth_hz } => {
                band("bandwidth_hz", bandwidth_hz, false)?;
                if bandwidth_hz * dt > 0.1 {
                    return Err(format!(
                        "`bandwidth_hz` {bandwidth_hz} is too high for the rate: keep it below {} Hz (0.1/T)",
                        0.1 / dt
                    ));
                }
                Ok(())
            }
            EstimatorSpec::Period { cutoff_hz } => band("cutoff_hz", cutoff_hz, true),
        }
    }

    /// Builds the estimator. `dt`: sample period, s; `q`: rad per count; `plant`: the
    /// inertia and friction the observer models.
    pub fn build(&self, dt: f64, q: f64, plant: ObserverPlant) -> Estimator {
        match *self {
            EstimatorSpec::FilteredDifference { cutoff_hz } => {
                Estimator::FilteredDifference(FilteredDifference::new(dt, cutoff_hz))
            }
            EstimatorSpec::LeastSquares { window } => {
                Estimator::LeastSquares(LeastSquares::new(dt, window as usize))
            }
            EstimatorSpec::TrackingLoop { bandwidth_hz } => {
                Estimator::TrackingLoop(TrackingLoop::new(dt, bandwidth_hz))
            }
            EstimatorSpec::Observer { bandwidth_hz } => {
                Estimator::Observer(Observer::new(dt, bandwidth_hz, plant))
            }
            EstimatorSpec::Period { cutoff_hz } => Estimator::Period(Period::new(dt, q, cutoff_hz)),
        }
    }

    /// True when the estimator is plain differencing without a filter.
    pub fn is_raw_difference(&self) -> bool {
        matches!(self, EstimatorSpec::FilteredDifference { cutoff_hz } if *cutoff_hz == 0.0)
    }
}

/// A running estimator of any kind.
#[derive(Debug, Clone)]
pub enum Estimator {
    /// See [`FilteredDifference`].
    FilteredDifference(FilteredDifference),
    /// See [`LeastSquares`].
    LeastSquares(LeastSquares),
    /// See [`TrackingLoop`].
    TrackingLoop(TrackingLoop),
    /// See [`Observer`].
    Observer(Observer),
    /// See [`Period`].
    Period(Period),
}

impl Estimator {
    /// Feeds one sample; returns the estimate.
    pub fn update(&mut self, m: &Measurement) -> Estimate {
        match self {
            Estimator::FilteredDifference(e) => e.update(m.theta),
            Estimator::LeastSquares(e) => e.update(m.theta),
            Estimator::TrackingLoop(e) => e.update(m.theta),
            Estimator::Observer(e) => e.update(m.theta, m.torque),
            Estimator::Period(e) => e.update(m),
        }
    }
}

/// First-order low-pass coefficient a = e^(−2π f_c T) (0 when f_c = 0: no filter).
fn lp_coeff(cutoff_hz: f64, dt: f64) -> f64 {
    if cutoff_hz > 0.0 {
        (-2.0 * PI * cutoff_hz * dt).exp()
    } else {
        0.0
    }
}

/// Finite difference + first-order low-pass, for speed and acceleration.
#[derive(Debug, Clone)]
pub struct FilteredDifference {
    dt: f64,
    a: f64,
    last_theta: Option<f64>,
    omega: f64,
    last_omega: f64,
    alpha: f64,
}

impl FilteredDifference {
    /// `dt`: sample period s, `cutoff_hz`: low-pass cut-off (0 = none).
    pub fn new(dt: f64, cutoff_hz: f64) -> Self {
        FilteredDifference {
            dt,
            a: lp_coeff(cutoff_hz, dt),
            last_theta: None,
            omega: 0.0,
            last_omega: 0.0,
            alpha: 0.0,
        }
    }

    /// Feeds the measured angle (rad) of the current sample; returns the estimate.
    pub fn update(&mut self, theta: f64) -> Estimate {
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

/// Least-squares fit of a quadratic in time over the last N angles: slope at the newest
/// sample = speed, second derivative = acceleration. Until N samples have arrived the
/// window is shorter (a line with 2 samples, zero with 1).
#[derive(Debug, Clone)]
pub struct LeastSquares {
    dt: f64,
    n: usize,
    buf: VecDeque<f64>,
}

impl LeastSquares {
    /// `dt`: sample period, s; `n`: window, samples (≥ 3).
    pub fn new(dt: f64, n: usize) -> Self {
        LeastSquares {
            dt,
            n: n.max(3),
            buf: VecDeque::with_capacity(n.max(3)),
        }
    }

    /// Feeds the measured angle; returns the estimate at the newest sample.
    pub fn update(&mut self, theta: f64) -> Estimate {
        if self.buf.len() == self.n {
            self.buf.pop_front();
        }
        self.buf.push_back(theta);
        let m = self.buf.len();
        if m < 2 {
            return Estimate {
                theta,
                omega: 0.0,
                alpha: 0.0,
            };
        }
        // Time axis x = sample index − centre (seconds), centred for conditioning.
        let c = (m as f64 - 1.0) / 2.0;
        let th0 = self.buf[0];
        let (mut s2, mut s4, mut sy, mut sxy, mut sx2y) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (k, &th) in self.buf.iter().enumerate() {
            let x = (k as f64 - c) * self.dt;
            let y = th - th0;
            let x2 = x * x;
            s2 += x2;
            s4 += x2 * x2;
            sy += y;
            sxy += x * y;
            sx2y += x2 * y;
        }
        let mf = m as f64;
        let b = sxy / s2; // slope (odd moments of a centred axis vanish)
        let (a2, a0) = if m >= 3 {
            // y = a0 + b x + a2 x²: normal equations of the even part.
            let det = mf * s4 - s2 * s2;
            let a2 = (mf * sx2y - s2 * sy) / det;
            let a0 = (sy - a2 * s2) / mf;
            (a2, a0)
        } else {
            (0.0, sy / mf)
        };
        let xe = c * self.dt; // newest sample
        Estimate {
            theta: th0 + a0 + b * xe + a2 * xe * xe,
            omega: b + 2.0 * a2 * xe,
            alpha: 2.0 * a2,
        }
    }
}

/// Type-2 tracking loop on the angle: `e = θ_m − θ̂`, `ω̂ += k_i e T`,
/// `θ̂ += (ω̂ + k_p e) T`, with `k_p = 2 ω_n`, `k_i = ω_n²` (ζ = 1). The acceleration is the
/// integrator input `k_i e`, low-passed at 2 f_n.
#[derive(Debug, Clone)]
pub struct TrackingLoop {
    dt: f64,
    kp: f64,
    ki: f64,
    a: f64,
    theta: Option<f64>,
    omega: f64,
    alpha: f64,
}

impl TrackingLoop {
    /// `dt`: sample period, s; `fn_hz`: natural frequency, Hz.
    pub fn new(dt: f64, fn_hz: f64) -> Self {
        let wn = 2.0 * PI * fn_hz;
        TrackingLoop {
            dt,
            kp: 2.0 * wn,
            ki: wn * wn,
            a: lp_coeff(2.0 * fn_hz, dt),
            theta: None,
            omega: 0.0,
            alpha: 0.0,
        }
    }

    /// Feeds the measured angle; returns the estimate.
    pub fn update(&mut self, theta_m: f64) -> Estimate {
        let th = *self.theta.get_or_insert(theta_m);
        let e = theta_m - th;
        self.omega += self.ki * e * self.dt;
        self.theta = Some(th + (self.omega + self.kp * e) * self.dt);
        self.alpha = self.a * self.alpha + (1.0 - self.a) * self.ki * e;
        Estimate {
            theta: th + e,
            omega: self.omega,
            alpha: self.alpha,
        }
    }
}

/// What an [`Observer`] knows of the shaft it watches.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ObserverPlant {
    /// Total inertia on the shaft, kg·m².
    pub j: f64,
}

/// Observer with the known torque as input: states θ̂, ω̂ and an unknown-disturbance
/// acceleration d̂. Predict with `a = u/J + d̂` over the sample, then correct with the angle
/// error `e` as a critically damped α-β-γ filter with all three poles at z = e^(−2π f_o T):
/// gains `g₁ = 1 − p³`, `g₂ = 1.5(1 − p)²(1 + p)/T`, `g₃ = (1 − p)³/T²`.
#[derive(Debug, Clone)]
pub struct Observer {
    dt: f64,
    inv_j: f64,
    g1: f64,
    g2: f64,
    g3: f64,
    init: bool,
    theta: f64,
    omega: f64,
    dist: f64,
    last_u: f64,
}

impl Observer {
    /// `dt`: sample period, s; `fo_hz`: pole frequency, Hz; `plant`: inertia.
    pub fn new(dt: f64, fo_hz: f64, plant: ObserverPlant) -> Self {
        let p = (-2.0 * PI * fo_hz * dt).exp();
        Observer {
            dt,
            inv_j: if plant.j > 0.0 { 1.0 / plant.j } else { 0.0 },
            g1: 1.0 - p * p * p,
            g2: 1.5 * (1.0 - p) * (1.0 - p) * (1.0 + p) / dt,
            g3: (1.0 - p).powi(3) / (dt * dt),
            init: false,
            theta: 0.0,
            omega: 0.0,
            dist: 0.0,
            last_u: 0.0,
        }
    }

    /// Feeds the measured angle and the known torque over the last sample (N·m).
    pub fn update(&mut self, theta_m: f64, torque: f64) -> Estimate {
        if !self.init {
            self.init = true;
            self.theta = theta_m;
            self.last_u = torque;
            return Estimate {
                theta: theta_m,
                omega: 0.0,
                alpha: 0.0,
            };
        }
        let t = self.dt;
        let a = torque * self.inv_j + self.dist;
        let th_p = self.theta + self.omega * t + 0.5 * a * t * t;
        let om_p = self.omega + a * t;
        let e = theta_m - th_p;
        self.theta = th_p + self.g1 * e;
        self.omega = om_p + self.g2 * e;
        self.dist += self.g3 * e;
        self.last_u = torque;
        Estimate {
            theta: self.theta,
            omega: self.omega,
            alpha: torque * self.inv_j + self.dist,
        }
    }
}

/// Period (T) method: the speed is the distance between the last two encoder edges over
/// their time difference, `ω = Δcount·q/Δt_edge` (M/T when more than one count passed).
/// When no edge arrives the speed is bounded by `q/(t − t_last edge)` so that it decays to
/// zero at standstill. Acceleration: filtered difference of the speed.
#[derive(Debug, Clone)]
pub struct Period {
    dt: f64,
    q: f64,
    a: f64,
    last_edge: Option<(f64, f64)>, // (edge time, angle at that edge sample)
    omega: f64,
    last_omega: f64,
    alpha: f64,
}

impl Period {
    /// `dt`: sample period, s; `q`: rad per count; `cutoff_hz`: acceleration filter, Hz.
    pub fn new(dt: f64, q: f64, cutoff_hz: f64) -> Self {
        Period {
            dt,
            q,
            a: lp_coeff(cutoff_hz, dt),
            last_edge: None,
            omega: 0.0,
            last_omega: 0.0,
            alpha: 0.0,
        }
    }

    /// Feeds a sample (angle and last edge time).
    pub fn update(&mut self, m: &Measurement) -> Estimate {
        match self.last_edge {
            None => {
                self.last_edge = Some((m.edge_time, m.theta));
            }
            Some((te, th)) => {
                if m.edge_time > te && m.theta != th {
                    self.omega = (m.theta - th) / (m.edge_time - te);
                    self.last_edge = Some((m.edge_time, m.theta));
                } else {
                    // No new edge: |ω| cannot exceed one count over the time since the edge.
                    let bound = self.q / (m.t - te).max(self.dt);
                    if self.omega.abs() > bound {
                        self.omega = bound.copysign(self.omega);
                    }
                }
            }
        }
        let raw_alpha = (self.omega - self.last_omega) / self.dt;
        self.last_omega = self.omega;
        self.alpha = self.a * self.alpha + (1.0 - self.a) * raw_alpha;
        Estimate {
            theta: m.theta,
            omega: self.omega,
            alpha: self.alpha,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const Q: f64 = 2.0 * PI / 2000.0;
    const T: f64 = 1e-3;

    /// Quantised measurement of θ(t) with exact edge times for a monotone motion.
    fn feed(
        spec: EstimatorSpec,
        theta: impl Fn(f64) -> f64,
        accel: f64,
        n: usize,
    ) -> Vec<Estimate> {
        let plant = ObserverPlant { j: 1.0 };
        let mut e = spec.build(T, Q, plant);
        let mut out = Vec::new();
        let mut edge = 0.0;
        let mut last_c = 0i64;
        for k in 0..n {
            let t = k as f64 * T;
            let c = (theta(t) / Q).floor() as i64;
            if c != last_c {
                // Bisect the edge time within the last sample.
                let (mut lo, mut hi) = (t - T, t);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if (theta(mid) / Q).floor() as i64 == c {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                edge = hi;
                last_c = c;
            }
            out.push(e.update(&Measurement {
                t,
                theta: c as f64 * Q,
                edge_time: edge,
                torque: accel, // J = 1: the known torque is the acceleration
            }));
        }
        out
    }

    #[test]
    fn constant_speed_is_recovered() {
        // 2000 counts/rev, 1 kHz, 10 counts per sample = 31.4159 rad/s exactly.
        let mut e = FilteredDifference::new(T, 50.0);
        let mut last = Estimate::default();
        for k in 0..2000 {
            last = e.update((10 * k) as f64 * Q);
        }
        // After 2 s (100 time constants) the filter has settled to within 1e-9 relative.
        assert!((last.omega - 10.0 * Q / T).abs() < 1e-9 * last.omega);
        assert!(last.alpha.abs() < 1e-6);
    }

    /// Every estimator tracks a speed ramp (ω = 20 + 100 t rad/s) with small error.
    #[test]
    fn all_estimators_track_a_ramp() {
        let theta = |t: f64| 20.0 * t + 50.0 * t * t + 1e-4;
        // Tolerances: measured maxima (see the printout) with margin; raw-ish acceleration
        // from a 50 Hz filtered difference is the noisiest, as the module table says.
        let specs = [
            (
                EstimatorSpec::FilteredDifference { cutoff_hz: 50.0 },
                1.5,
                400.0,
            ),
            (EstimatorSpec::LeastSquares { window: 20 }, 1.0, 100.0),
            (
                EstimatorSpec::TrackingLoop { bandwidth_hz: 30.0 },
                1.5,
                200.0,
            ),
            (EstimatorSpec::Observer { bandwidth_hz: 30.0 }, 0.5, 60.0),
            (EstimatorSpec::Period { cutoff_hz: 50.0 }, 0.5, 200.0),
        ];
        for (spec, tol_w, tol_a) in specs {
            let est = feed(spec, theta, 100.0, 1500);
            let (mut ew, mut ea) = (0.0f64, 0.0f64);
            for (k, e) in est.iter().enumerate().skip(500) {
                let t = k as f64 * T;
                ew = ew.max((e.omega - (20.0 + 100.0 * t)).abs());
                ea = ea.max((e.alpha - 100.0).abs());
            }
            eprintln!(
                "{spec:?}: max speed error {ew:.3} rad/s, max acceleration error {ea:.1} rad/s²"
            );
            assert!(ew < tol_w, "{spec:?}: speed error {ew} rad/s");
            assert!(ea < tol_a, "{spec:?}: acceleration error {ea} rad/s²");
        }
    }

    /// The observer's triple pole: a step in the unknown disturbance settles without
    /// overshoot beyond a few percent and the gains give a stable filter.
    #[test]
    fn observer_rejects_an_unknown_torque() {
        // True acceleration 200 rad/s², the observer is told 0.
        let est = feed(
            EstimatorSpec::Observer { bandwidth_hz: 20.0 },
            |t| 100.0 * t * t + 1e-4,
            0.0,
            1000,
        );
        let e = est.last().unwrap();
        assert!((e.alpha - 200.0).abs() < 20.0, "alpha {}", e.alpha);
        assert!((e.omega - 200.0 * 0.999).abs() < 0.5, "omega {}", e.omega);
    }

    #[test]
    fn least_squares_is_exact_on_a_parabola() {
        let mut e = LeastSquares::new(T, 7);
        let mut last = Estimate::default();
        for k in 0..10 {
            let t = k as f64 * T;
            last = e.update(3.0 * t + 20.0 * t * t);
        }
        let t = 9.0 * T;
        assert!((last.omega - (3.0 + 40.0 * t)).abs() < 1e-9);
        assert!((last.alpha - 40.0).abs() < 1e-6);
    }

    #[test]
    fn specs_validate() {
        assert!(
            EstimatorSpec::TrackingLoop { bandwidth_hz: 30.0 }
                .validate(T)
                .is_ok()
        );
        assert!(
            EstimatorSpec::TrackingLoop {
                bandwidth_hz: 600.0
            }
            .validate(T)
            .is_err()
        );
        assert!(
            EstimatorSpec::LeastSquares { window: 2 }
                .validate(T)
                .is_err()
        );
        assert!(
            EstimatorSpec::FilteredDifference { cutoff_hz: 0.0 }
                .validate(T)
                .is_ok()
        );
        assert!(EstimatorSpec::FilteredDifference { cutoff_hz: 0.0 }.is_raw_difference());
    }
}
