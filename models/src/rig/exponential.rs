//! The exponential integrator of the rig plant (`integrator: (method: Exponential)`, the
//! default): each amplifier regime's linear part exactly, through the matrix exponential of
//! an augmented system, and the nonlinear torques by collocation with a polynomial in time,
//! on adaptive substeps `dt/2^k` whose local error is estimated and bounded. The method and
//! its error bound are described in the module documentation of `rig`.
//!
//! Over a substep of length h from state x0 the model is written
//! `ẋ = M x + w + U g(x, t)` with `M` the linear part of the current regime plus the
//! linearised slope of the nonlinear torques, `w` the held input (in the current rows) and
//! `g ∈ R²` the remaining accelerations of the two inertias (Coulomb friction, load).
//! Replacing g by the quartic `p(s) = Σ_k r_k (s/h)^k / k!` makes the system linear and
//! autonomous in `y = (x, w, r_0..r_4)` (18 states: `r_k' = r_{k+1}/h`), so
//! `x(s) = [exp(s Ã)]_x y0` exactly; the state rows of `exp(j h/8 · Ã)`, j = 1..8 (nodes
//! at j = 2, 4, 6, 8, the rest dense output for encoder edges), are computed once per
//! (regime, slope level, h) and cached. Results do not depend on what is cached: a
//! propagator is a function of its key only, so the method is deterministic bit for bit.

use super::amp_regime::{Affine, Regime, affine, classify};
use super::{Plant, X};
use crate::encoder::Encoder;
use crate::motor::MotorParams;
use nalgebra::SMatrix;
use nalgebra::linalg::balancing::{balance_parlett_reinsch, unbalance};
use std::collections::HashMap;

/// State dimension.
const N: usize = 6;
/// Coefficients of the forcing polynomial per component (degree 4).
const NP: usize = 5;
/// Augmented dimension: state, two input rates, 2 × NP polynomial coefficients.
const NA: usize = N + 2 + 2 * NP;
/// Dense-output points of a substep (the collocation nodes are every second one; the
/// others serve the encoder edges).
const NS: usize = 8;
/// Finest substep: dt / 2^LMAX (≈ 1 ns at 1 kHz); amplifier regime changes are located
/// to within it.
const LMAX: u32 = 20;
/// Spacing of the slope grid in ζ = ln(1 + h σ/J); slopes with h σ/J below it stay out
/// of the matrix.
const DZETA: f64 = 0.25;
/// Most fixed-point sweeps per attempt.
const MAX_SWEEPS: usize = 8;
/// The fixed-point iteration has converged when its last change of the node states is below
/// this fraction of the error bound (what is left is that change times ρ/(1 − ρ), ρ ≤ 0.29
/// the contraction factor at the substep start).
const CONVERGED: f64 = 0.5;
/// The substep doubles when the error estimate is below this fraction of the bound.
const GROW: f64 = 1.0 / 64.0;
/// Propagators of the warm-up list computed in a cycle that needed none (≈ 20 µs each).
const WARMUP_PER_CYCLE: usize = 3;
/// Most cached propagators (14 KB each) before the cache is emptied.
const CACHE_CAP: usize = 256;

type Mat = [[f64; N]; N];
type Rows = [[f64; NA]; N];
/// The same block stored by columns (`cols[k][i]` = row i, column k), so that a state is a
/// sum of columns with six independent lanes.
type Cols = [[f64; N]; NA];
type Aug = [f64; NA];

/// Work counters of the exponential method (cumulative since the rig was built).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IntegratorStats {
    /// `step` calls.
    pub cycles: u64,
    /// Accepted substeps.
    pub substeps: u64,
    /// Rejected substep attempts (error bound not met or iteration not converged).
    pub rejected: u64,
    /// Evaluations of the right-hand side.
    pub evaluations: u64,
    /// Matrix exponentials computed (propagators added to the cache).
    pub exponentials: u64,
    /// Amplifier regime changes, each located to within dt/2^20.
    pub events: u64,
    /// Substeps of dt/2^20 accepted although the bound was not met.
    pub forced: u64,
}

/// The propagator of one (regime, slope level, h): `cols[j-1]` holds the state rows of
/// `exp(j h/ns · Ã)` (by columns).
struct Prop {
    h: f64,
    m: Mat,
    /// Slope rates (1/s) in `m`, added back in the residual.
    lam: [f64; 2],
    cols: Vec<Cols>,
}

impl Prop {
    /// Computes the propagator of `m` over `h` with `ns` dense-output points.
    fn new(m: &Mat, lam: [f64; 2], h: f64, ns: usize) -> Prop {
        let tau = h / ns as f64;
        let mut a = SMatrix::<f64, NA, NA>::zeros();
        for i in 0..N {
            for j in 0..N {
                a[(i, j)] = m[i][j] * tau;
            }
        }
        a[(4, 6)] = tau;
        a[(5, 7)] = tau;
        a[(1, 8)] = tau;
        a[(3, 9)] = tau;
        for k in 0..NP - 1 {
            for c in 0..2 {
                a[(8 + 2 * k + c, 8 + 2 * (k + 1) + c)] = tau / h;
            }
        }
        let d = balance_parlett_reinsch(&mut a);
        let mut e = a.exp();
        unbalance(&mut e, &d);
        let mut rows = Vec::with_capacity(ns);
        let mut r: Rows = [[0.0; NA]; N];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = e[(i, j)];
            }
        }
        rows.push(r);
        for _ in 1..ns {
            let prev = rows[rows.len() - 1];
            let mut next: Rows = [[0.0; NA]; N];
            for i in 0..N {
                for k in 0..NA {
                    let p = prev[i][k];
                    if p != 0.0 {
                        for j in 0..NA {
                            next[i][j] += p * e[(k, j)];
                        }
                    }
                }
            }
            rows.push(next);
        }
        let cols = rows
            .iter()
            .map(|r| {
                let mut c: Cols = [[0.0; N]; NA];
                for (i, row) in r.iter().enumerate() {
                    for (k, v) in row.iter().enumerate() {
                        c[k][i] = *v;
                    }
                }
                c
            })
            .collect();
        Prop {
            h,
            m: *m,
            lam,
            cols,
        }
    }

    /// Dense-output points.
    fn ns(&self) -> usize {
        self.cols.len()
    }

    /// State at dense-output point `j` (0 = start, `ns` = end) from the augmented `y`.
    fn at(&self, j: usize, y: &Aug) -> X {
        if j == 0 {
            let mut x = [0.0; N];
            x.copy_from_slice(&y[..N]);
            return x;
        }
        let mut x = [0.0; N];
        for (col, yk) in self.cols[j - 1].iter().zip(y) {
            for (xi, c) in x.iter_mut().zip(col) {
                *xi += c * yk;
            }
        }
        x
    }

    /// Derivative of the state at fraction `s` of the substep under polynomial forcing.
    fn xdot(&self, x: &X, y: &Aug, s: f64) -> X {
        let mut d = [0.0; N];
        for (di, mi) in d.iter_mut().zip(&self.m) {
            *di = dot(mi, x);
        }
        d[4] += y[6];
        d[5] += y[7];
        d[1] += poly(y, 0, s);
        d[3] += poly(y, 1, s);
        d
    }
}

fn dot<const K: usize>(a: &[f64; K], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p * q).sum()
}

/// Forcing polynomial of component `c` at fraction `s` of the substep, rad/s².
fn poly(y: &Aug, c: usize, s: f64) -> f64 {
    const INV: [f64; NP] = [1.0, 0.5, 1.0 / 3.0, 0.25, 0.2];
    let mut v = 0.0;
    let mut f = 1.0;
    for (k, inv) in INV.iter().enumerate() {
        v += y[8 + 2 * k + c] * f;
        f *= s * inv;
    }
    v
}

/// Cache key of a propagator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct Key {
    h: u64,
    regimes: [Regime; 2],
    levels: [u16; 2],
}

/// Coulomb friction of one motor: torque `tc`, 1/ω_c and the slope at zero speed tc/ω_c.
#[derive(Clone, Copy, Default)]
struct Coulomb {
    tc: f64,
    inv_speed: f64,
    slope0: f64,
}

impl Coulomb {
    fn of(m: &MotorParams) -> Coulomb {
        Coulomb {
            tc: m.coulomb,
            inv_speed: 1.0 / m.coulomb_speed,
            slope0: m.coulomb / m.coulomb_speed,
        }
    }

    /// Torque (N·m) at `omega`.
    fn torque(&self, omega: f64) -> f64 {
        if self.tc == 0.0 {
            0.0
        } else {
            self.tc * tanh(omega * self.inv_speed)
        }
    }

    /// Slope (N·m·s/rad) at `omega`.
    fn slope(&self, omega: f64) -> f64 {
        if self.tc == 0.0 {
            0.0
        } else {
            let th = tanh(omega * self.inv_speed);
            self.slope0 * (1.0 - th * th)
        }
    }
}

/// Linear parameters of the mechanics.
struct Lin {
    rigid: bool,
    has_m2: bool,
    /// Coulomb friction of the actuator and of the load motor (zero without one).
    coulomb: [Coulomb; 2],
    /// 1/J1, 1/J_far, 1/(J1 + J_far), 1/(kg·m²).
    inv_j: [f64; 3],
    j1: f64,
    jf: f64,
    jt: f64,
    ks: f64,
    c: f64,
    b1: f64,
    b2: f64,
    bl: f64,
    kt1: f64,
    kt2: f64,
}

/// Error weights: 1 / (tolerance × full scale) per component.
#[derive(Clone, Copy, Default)]
struct Scales {
    dt: f64,
    theta: f64,
    omega: f64,
    i1: f64,
    i2: f64,
    twist: f64,
}

impl Scales {
    fn new(plant: &Plant, tol: f64, dt: f64) -> Scales {
        let p = &plant.params;
        let mut omega_fs = 0.0f64;
        let mut t_fs = 0.0f64;
        let mut i_fs = [0.0f64; 2];
        let mut add = |k: usize, m: &MotorParams, a: &crate::amplifier::AmplifierParams| {
            omega_fs = omega_fs.max(a.supply_v.min(m.u_max) / m.ke);
            let lim = a.i_limit.min(m.i_max);
            i_fs[k] = lim;
            t_fs = t_fs.max(m.kt * lim);
        };
        add(0, &p.actuator, &p.actuator_amp);
        if let (Some(m), Some(a)) = (&p.load_motor, &p.load_motor_amp) {
            add(1, m, a);
        }
        let inv = |fs: f64| if fs > 0.0 { 1.0 / (tol * fs) } else { 0.0 };
        Scales {
            dt,
            theta: inv(omega_fs * dt),
            omega: inv(omega_fs),
            i1: inv(i_fs[0]),
            i2: inv(i_fs[1]),
            twist: plant.ks.map_or(0.0, |ks| inv(t_fs / ks)),
        }
    }

    /// Weighted max-norm of a state difference (1 = at the bound).
    fn norm(&self, d: &X) -> f64 {
        (d[0].abs() * self.theta)
            .max(d[2].abs() * self.theta)
            .max((d[0] - d[2]).abs() * self.twist)
            .max(d[1].abs() * self.omega)
            .max(d[3].abs() * self.omega)
            .max(d[4].abs() * self.i1)
            .max(d[5].abs() * self.i2)
    }
}

/// Constant data of the method.
struct Cfg {
    lin: Lin,
    tol: f64,
    /// Quartic through the nodes 0, 1/4, …, 1: coefficients r = fit5 · g.
    fit5: [[f64; 5]; 5],
    /// Quartic minus the cubic through 0, 1/4, 3/4, 1 (the error estimate): coefficients
    /// = err5 · g.
    err5: [[f64; 5]; 5],
}

/// The outcome of one attempted substep.
struct Trial {
    /// Augmented initial vector with the final polynomial, in coordinates shifted by
    /// `shift` (θ1 and θ2 relative to θ1 at the substep start).
    y: Aug,
    shift: f64,
    x_end: X,
    /// Error estimate, in units of the bound.
    err: f64,
    converged: bool,
    /// An amplifier regime differs from the substep's at a node.
    event: bool,
}

/// The exponential method's state: propagator cache, step level, carried regime.
pub(crate) struct Exponential {
    cfg: Cfg,
    scales: Scales,
    cache: HashMap<Key, usize>,
    props: Vec<Prop>,
    current: Option<(Key, usize)>,
    level: u32,
    last_regimes: [Regime; 2],
    /// Propagators computed ahead of use, a few per cycle that computed none (the linear
    /// regime and each single-limit regime at every level, for the last `dt`).
    warmup: Vec<Key>,
    /// The last substep's polynomial (the start of the next fixed-point iteration), valid
    /// for a substep starting at its end.
    guess: Option<Guess>,
    pub(crate) stats: IntegratorStats,
}

/// The polynomial of the substep that ended at `t`, of length `h`.
#[derive(Clone, Copy)]
struct Guess {
    t: f64,
    h: f64,
    y: Aug,
}

impl Guess {
    /// Change of the residual of component `c` from `t` to `t + tau`, extrapolated.
    fn increment(&self, c: usize, tau: f64) -> f64 {
        poly(&self.y, c, 1.0 + tau / self.h) - poly(&self.y, c, 1.0)
    }
}

fn inverse<const K: usize>(v: [[f64; K]; K]) -> [[f64; K]; K] {
    let m = nalgebra::SMatrix::<f64, K, K>::from_fn(|i, j| v[i][j]);
    let inv = m.try_inverse().expect("interpolation nodes are distinct");
    let mut o = [[0.0; K]; K];
    for (i, row) in o.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = inv[(i, j)];
        }
    }
    o
}

/// Vandermonde matrix of the basis s^k/k! at nodes `s`.
fn vandermonde<const K: usize>(s: [f64; K]) -> [[f64; K]; K] {
    let mut v = [[0.0; K]; K];
    for (j, row) in v.iter_mut().enumerate() {
        let mut f = 1.0;
        for (k, x) in row.iter_mut().enumerate() {
            *x = f;
            f *= s[j] / (k + 1) as f64;
        }
    }
    v
}

impl Exponential {
    /// Prepares the method for `plant` (propagators are computed on first use).
    pub(crate) fn new(plant: &Plant) -> Exponential {
        let p = &plant.params;
        let (b2, kt2) = p.load_motor.as_ref().map_or((0.0, 0.0), |m| (m.b, m.kt));
        let lin = Lin {
            rigid: plant.ks.is_none(),
            has_m2: p.load_motor.is_some(),
            coulomb: [
                Coulomb::of(&p.actuator),
                p.load_motor
                    .as_ref()
                    .map_or_else(Coulomb::default, Coulomb::of),
            ],
            inv_j: [
                1.0 / plant.j1,
                if plant.j_far > 0.0 {
                    1.0 / plant.j_far
                } else {
                    0.0
                },
                1.0 / (plant.j1 + plant.j_far),
            ],
            j1: plant.j1,
            jf: plant.j_far,
            jt: plant.j1 + plant.j_far,
            ks: plant.ks.unwrap_or(0.0),
            c: plant.c,
            b1: p.actuator.b,
            b2,
            bl: p.load.as_ref().map_or(0.0, |l| l.viscous()),
            kt1: p.actuator.kt,
            kt2,
        };
        Exponential {
            cfg: Cfg {
                lin,
                tol: p.integrator.tolerance,
                fit5: inverse(vandermonde([0.0, 0.25, 0.5, 0.75, 1.0])),
                err5: {
                    let fit5 = inverse(vandermonde([0.0, 0.25, 0.5, 0.75, 1.0]));
                    let fit4 = inverse(vandermonde([0.0, 0.25, 0.75, 1.0]));
                    let mut e = fit5;
                    for (k, row) in fit4.iter().enumerate() {
                        for (q, j) in [0, 1, 3, 4].into_iter().enumerate() {
                            e[k][j] -= row[q];
                        }
                    }
                    e
                },
            },
            scales: Scales::default(),
            cache: HashMap::new(),
            props: Vec::new(),
            current: None,
            level: 0,
            last_regimes: [Regime::Linear; 2],
            warmup: Vec::new(),
            guess: None,
            stats: IntegratorStats::default(),
        }
    }

    /// Forgets the history (after the state was set from outside).
    pub(crate) fn reset(&mut self) {
        self.guess = None;
        self.last_regimes = [Regime::Linear; 2];
    }

    /// Advances `x` from `t0` over `dt` with the plant's held input, recording edge times.
    pub(crate) fn step(
        &mut self,
        plant: &mut Plant,
        encoder: &Encoder,
        x: &mut X,
        t0: f64,
        dt: f64,
        edge_time: &mut [f64; 2],
    ) {
        if self.scales.dt != dt {
            self.scales = Scales::new(plant, self.cfg.tol, dt);
            self.warmup = warmup_keys(&self.cfg.lin, dt);
        }
        self.stats.cycles += 1;
        let built = self.stats.exponentials;
        let span = |l: u32| 1u64 << (LMAX - l);
        let total = 1u64 << LMAX;
        let mut pos = 0u64;
        let mut lev = self.level;
        while pos < total {
            while !pos.is_multiple_of(span(lev)) || pos + span(lev) > total {
                lev += 1;
            }
            let ts = t0 + dt * (pos as f64 / total as f64);
            let regimes = regimes_at(plant, x);
            project_on_limit(plant, x, regimes, self.last_regimes);
            let guess = self.guess.filter(|g| g.t == ts);
            let lam = slopes(&self.cfg.lin, plant, ts, x);
            loop {
                let h = dt * (span(lev) as f64 / total as f64);
                let key = Key {
                    h: h.to_bits(),
                    regimes,
                    levels: [level_of(h, lam[0]), level_of(h, lam[1])],
                };
                let pi = self.prop_index(key, plant);
                let prop = &self.props[pi];
                let trial = attempt(
                    &self.cfg,
                    &self.scales,
                    prop,
                    plant,
                    regimes,
                    ts,
                    x,
                    guess,
                    &mut self.stats,
                );
                let ok = trial.converged && trial.err <= 1.0;
                if lev < LMAX && (!ok || trial.event) {
                    // The estimate scales as h^5: jump to the level that should meet it; an
                    // amplifier event is approached by halving.
                    self.stats.rejected += 1;
                    let jump = if ok {
                        1
                    } else if trial.converged && trial.err.is_finite() {
                        (trial.err.log2() / 5.0).ceil().clamp(1.0, 8.0) as u32
                    } else {
                        2
                    };
                    lev = (lev + jump).min(LMAX);
                    continue;
                }
                if !ok {
                    self.stats.forced += 1;
                }
                if trial.event {
                    self.stats.events += 1;
                }
                self.guess = Some(Guess {
                    t: ts + h,
                    h,
                    y: trial.y,
                });
                let rigid = self.cfg.lin.rigid;
                edges(prop, &trial, x, ts, encoder, rigid, edge_time);
                *x = trial.x_end;
                if rigid {
                    x[2] = x[0];
                    x[3] = x[1];
                }
                self.stats.substeps += 1;
                self.last_regimes = regimes;
                pos += span(lev);
                // Grow while the estimate allows and the position is aligned.
                let mut e = trial.err;
                while ok && !trial.event && e < GROW && lev > 0 && pos.is_multiple_of(span(lev - 1))
                {
                    lev -= 1;
                    e *= 32.0;
                }
                break;
            }
        }
        self.level = lev;
        if self.stats.exponentials == built {
            for _ in 0..WARMUP_PER_CYCLE {
                if let Some(key) = self.warmup.pop() {
                    self.prop_index(key, plant);
                }
            }
        }
    }

    /// Computes every propagator of the warm-up list for cycles of `dt` (s) now.
    pub(crate) fn prepare(&mut self, plant: &Plant, dt: f64) {
        if self.scales.dt != dt {
            self.scales = Scales::new(plant, self.cfg.tol, dt);
            self.warmup = warmup_keys(&self.cfg.lin, dt);
        }
        while let Some(key) = self.warmup.pop() {
            self.prop_index(key, plant);
        }
    }

    /// The cached propagator for `key` (computed on a miss).
    fn prop_index(&mut self, key: Key, plant: &Plant) -> usize {
        if let Some((k, i)) = self.current
            && k == key
        {
            return i;
        }
        let i = match self.cache.get(&key) {
            Some(&i) => i,
            None => {
                if self.props.len() >= CACHE_CAP {
                    self.current = None;
                    self.cache.clear();
                    self.props.clear();
                }
                let h = f64::from_bits(key.h);
                let lam = [level_rate(h, key.levels[0]), level_rate(h, key.levels[1])];
                let m = matrix(&self.cfg.lin, plant, key.regimes, lam);
                self.props.push(Prop::new(&m, lam, h, NS));
                self.stats.exponentials += 1;
                let i = self.props.len() - 1;
                self.cache.insert(key, i);
                i
            }
        };
        self.current = Some((key, i));
        i
    }
}

/// The keys computed ahead of use for cycles of `dt`, in reverse order of priority: the
/// linear regime at every level with the friction slopes of a rig at rest (the start) and
/// with zero slope (zero-speed crossings), then each amplifier at its upper and lower limit
/// with the other linear (saturating commands).
fn warmup_keys(lin: &Lin, dt: f64) -> Vec<Key> {
    use Regime::{High, Linear, Low};
    let rest = {
        let s1 = lin.coulomb[0].slope0;
        let s2 = lin.coulomb[1].slope0;
        if lin.rigid {
            [(s1 + s2) / lin.jt, 0.0]
        } else {
            [s1 / lin.j1, s2 / lin.jf]
        }
    };
    let mut pairs = vec![[Linear, Linear], [High, Linear], [Low, Linear]];
    if lin.has_m2 {
        pairs.extend([[Linear, High], [Linear, Low]]);
    }
    let mut keys = Vec::new();
    let h_of = |lev: u32| dt * ((1u64 << (LMAX - lev)) as f64 / (1u64 << LMAX) as f64);
    for lev in 0..=LMAX {
        let h = h_of(lev);
        keys.push(Key {
            h: h.to_bits(),
            regimes: [Linear, Linear],
            levels: [level_of(h, rest[0]), level_of(h, rest[1])],
        });
    }
    for regimes in pairs {
        for lev in 0..=LMAX {
            keys.push(Key {
                h: h_of(lev).to_bits(),
                regimes,
                levels: [0, 0],
            });
        }
    }
    keys.dedup();
    keys.reverse();
    keys
}

/// The amplifier regimes of both motors at state `x`.
fn regimes_at(plant: &Plant, x: &X) -> [Regime; 2] {
    let p = &plant.params;
    let r1 = classify(&p.actuator, &p.actuator_amp, plant.input.u1, x[4], x[1]);
    let r2 = match (&p.load_motor, &p.load_motor_amp) {
        (Some(m), Some(a)) => classify(m, a, plant.input.u2, x[5], x[3]),
        _ => Regime::Linear,
    };
    [r1, r2]
}

/// The affine forms of both motors in `regimes` for the held input.
fn affines(plant: &Plant, regimes: [Regime; 2]) -> [Affine; 2] {
    let p = &plant.params;
    let a1 = affine(&p.actuator, &p.actuator_amp, plant.input.u1, regimes[0]);
    let a2 = match (&p.load_motor, &p.load_motor_amp) {
        (Some(m), Some(a)) => affine(m, a, plant.input.u2, regimes[1]),
        _ => Affine::default(),
    };
    [a1, a2]
}

/// tanh through one `exp` (2–3 times faster than `f64::tanh`, which goes through `expm1`),
/// to within 4.5e-16 absolute (the Coulomb torque to within 1e-18 N·m on the Pittman;
/// relative precision near 0 is not needed there); exactly ±1 beyond 19.1, where tanh
/// rounds to ±1. The residual evaluates the Coulomb friction several times per substep.
fn tanh(x: f64) -> f64 {
    let a = x.abs();
    if a > 19.1 {
        1.0f64.copysign(x)
    } else {
        (1.0 - 2.0 / ((2.0 * a).exp() + 1.0)).copysign(x)
    }
}

/// The nonlinear torques on the two inertias at `x` (N·m: what M does not hold, without
/// the constant torque-current terms) and, with `rates`, the rates (1/s) of their local
/// slopes: Coulomb friction analytically, the load beyond its viscous part by a central
/// difference.
fn nonlinear(lin: &Lin, plant: &mut Plant, t: f64, x: &X, rates: bool) -> ([f64; 2], [f64; 2]) {
    let w2 = if lin.rigid { x[1] } else { x[3] };
    let th2 = if lin.rigid { x[0] } else { x[2] };
    let [c1, c2] = lin.coulomb;
    let (mut tl, mut sl) = (0.0, 0.0);
    if let Some(l) = &mut plant.load {
        tl = l.torque(t, th2, w2) - lin.bl * w2;
        if rates {
            let d = 1e-6 * w2.abs().max(1.0);
            let up = l.torque(t, th2, w2 + d);
            let dn = l.torque(t, th2, w2 - d);
            sl = ((up - dn) / (2.0 * d) - lin.bl).max(0.0);
        }
    }
    let f = [-c1.torque(x[1]), -c2.torque(w2) - tl];
    if !rates {
        return (f, [0.0; 2]);
    }
    let (s1, s2) = (c1.slope(x[1]), c2.slope(w2));
    let r = if lin.rigid {
        [(s1 + s2 + sl) * lin.inv_j[2], 0.0]
    } else {
        [s1 * lin.inv_j[0], (s2 + sl) * lin.inv_j[1]]
    };
    (f, r)
}

/// Rates (1/s) of the nonlinear torques' local slopes on the two inertias at `x`.
fn slopes(lin: &Lin, plant: &mut Plant, t: f64, x: &X) -> [f64; 2] {
    nonlinear(lin, plant, t, x, true).1
}

/// Grid level of rate `lam` (1/s) for substep `h`: floor(ln(1 + h λ) / DZETA).
fn level_of(h: f64, lam: f64) -> u16 {
    ((h * lam).ln_1p() / DZETA).floor().min(u16::MAX as f64) as u16
}

/// Rate (1/s) of grid level `k` for substep `h` (the middle of its interval; 0 for level 0).
fn level_rate(h: f64, k: u16) -> f64 {
    if k == 0 {
        0.0
    } else {
        ((k as f64 + 0.5) * DZETA).exp_m1() / h
    }
}

/// The linear part M for `regimes` with slope rates `lam` (1/s) on the two inertias.
fn matrix(lin: &Lin, plant: &Plant, regimes: [Regime; 2], lam: [f64; 2]) -> Mat {
    let [a1, a2] = affines(plant, regimes);
    let mut m = [[0.0; N]; N];
    if lin.rigid {
        let jt = lin.jt;
        m[0][1] = 1.0;
        m[2][1] = 1.0;
        m[1][1] = (lin.kt1 * a1.tq_w + lin.kt2 * a2.tq_w - lin.b1 - lin.b2 - lin.bl) / jt - lam[0];
        m[1][4] = lin.kt1 * a1.tq_i / jt;
        m[1][5] = lin.kt2 * a2.tq_i / jt;
        m[3] = m[1];
        m[4][1] = a1.di_w;
        m[5][1] = a2.di_w;
    } else {
        let (j1, jf, ks, c) = (lin.j1, lin.jf, lin.ks, lin.c);
        m[0][1] = 1.0;
        m[1][0] = -ks / j1;
        m[1][1] = (lin.kt1 * a1.tq_w - lin.b1 - c) / j1 - lam[0];
        m[1][2] = ks / j1;
        m[1][3] = c / j1;
        m[1][4] = lin.kt1 * a1.tq_i / j1;
        m[2][3] = 1.0;
        m[3][0] = ks / jf;
        m[3][1] = c / jf;
        m[3][2] = -ks / jf;
        m[3][3] = (lin.kt2 * a2.tq_w - lin.b2 - lin.bl - c) / jf - lam[1];
        m[3][5] = lin.kt2 * a2.tq_i / jf;
        m[4][1] = a1.di_w;
        m[5][3] = a2.di_w;
    }
    m[4][4] = a1.di_i;
    m[5][5] = if lin.has_m2 { a2.di_i } else { 0.0 };
    m
}

/// Adds the common angle `shift` (rad) back to θ1 and θ2.
fn unshift(mut x: X, shift: f64) -> X {
    x[0] += shift;
    x[2] += shift;
    x
}

/// Residual accelerations g (rad/s²) on the two speed rows: the torques that are not in
/// `M` (Coulomb friction, the load beyond its viscous part, the constant part of the
/// torque current) divided by the inertia, plus the slope `λ̃ ω` that `M` holds. Within the
/// regime `aff` is for, `f(x) = M x + w + U g` (checked by the tests).
fn residual(
    lin: &Lin,
    plant: &mut Plant,
    prop: &Prop,
    aff: &[Affine; 2],
    t: f64,
    x: &X,
) -> [f64; 2] {
    let f = nonlinear(lin, plant, t, x, false).0;
    let f1 = lin.kt1 * aff[0].tq_c + f[0];
    let f2 = lin.kt2 * aff[1].tq_c + f[1];
    if lin.rigid {
        let g = (f1 + f2) * lin.inv_j[2] + prop.lam[0] * x[1];
        [g, g]
    } else {
        [
            f1 * lin.inv_j[0] + prop.lam[0] * x[1],
            f2 * lin.inv_j[1] + prop.lam[1] * x[3],
        ]
    }
}

/// Voltage drive with inductance: when the current reaches its limit, the model holds it
/// there (di/dt = 0). A substep boundary falls up to dt/2^20 after the crossing, so the
/// current is put back on the limit (the exact value) when the regime has just changed.
fn project_on_limit(plant: &Plant, x: &mut X, regimes: [Regime; 2], last: [Regime; 2]) {
    let p = &plant.params;
    let motors = [
        Some((&p.actuator, &p.actuator_amp)),
        p.load_motor.as_ref().zip(p.load_motor_amp.as_ref()),
    ];
    for (k, ma) in motors.iter().enumerate() {
        let Some((m, a)) = ma else { continue };
        if a.mode != crate::amplifier::AmplifierMode::Voltage || m.l <= 0.0 {
            continue;
        }
        let lim = a.i_limit.min(m.i_max);
        let held = matches!(last[k], Regime::High | Regime::Low);
        match regimes[k] {
            Regime::High if !held && x[4 + k] > lim => x[4 + k] = lim,
            Regime::Low if !held && x[4 + k] < -lim => x[4 + k] = -lim,
            _ => {}
        }
    }
}

/// Fills the polynomial coefficients of `y` from node values `g[j]` at s = j/4.
fn fit(cfg: &Cfg, g: &[[f64; 2]; 5], y: &mut Aug) {
    y[8..].copy_from_slice(&combine(&cfg.fit5, g));
}

/// Polynomial coefficients `r[2k + c] = Σ_j mat[k][j] g[j][c]` (independent lanes).
fn combine(mat: &[[f64; 5]; 5], g: &[[f64; 2]; 5]) -> [f64; 2 * NP] {
    let mut r = [0.0; 2 * NP];
    for (j, gj) in g.iter().enumerate() {
        for k in 0..NP {
            r[2 * k] += mat[k][j] * gj[0];
            r[2 * k + 1] += mat[k][j] * gj[1];
        }
    }
    r
}

/// End-state change caused by a change `dr` of the polynomial coefficients.
fn end_effect(prop: &Prop, dr: &[f64; 2 * NP]) -> X {
    node_effect(prop, prop.ns(), dr)
}

/// Change of the state at dense-output point `j` (1..=ns) caused by a change `dr` of the
/// polynomial coefficients.
fn node_effect(prop: &Prop, j: usize, dr: &[f64; 2 * NP]) -> X {
    let mut d = [0.0; N];
    for (col, rk) in prop.cols[j - 1][8..].iter().zip(dr) {
        for (di, c) in d.iter_mut().zip(col) {
            *di += c * rk;
        }
    }
    d
}

/// One substep attempt from `x0` at `t0`: collocation with fixed-point sweeps, error
/// estimate and regime check at the nodes.
#[allow(clippy::too_many_arguments)]
fn attempt(
    cfg: &Cfg,
    scales: &Scales,
    prop: &Prop,
    plant: &mut Plant,
    regimes: [Regime; 2],
    t0: f64,
    x0: &X,
    guess: Option<Guess>,
    stats: &mut IntegratorStats,
) -> Trial {
    let h = prop.h;
    let ns = prop.ns();
    let aff = affines(plant, regimes);
    // The model only sees θ1 − θ2 (M x is invariant under a common shift of θ1, θ2, an
    // exact null vector of Ã): propagate relative to θ1, so that rounding scales with the
    // twist and not with the ever-growing angle.
    let shift = x0[0];
    let mut y: Aug = [0.0; NA];
    y[..N].copy_from_slice(x0);
    y[0] = 0.0;
    y[2] -= shift;
    y[6] = aff[0].di_c;
    y[7] = if cfg.lin.has_m2 { aff[1].di_c } else { 0.0 };
    let lin = &cfg.lin;
    let g0 = residual(lin, plant, prop, &aff, t0, x0);
    stats.evaluations += 1;
    // Start from the last substep's polynomial continued (its increments, added to the
    // exact g0, so that input steps and slope-level changes do not spoil the guess).
    let mut g = [[0.0; 2]; 5];
    for (j, gj) in g.iter_mut().enumerate() {
        let tau = h * j as f64 / 4.0;
        for c in 0..2 {
            gj[c] = g0[c] + guess.map_or(0.0, |q| q.increment(c, tau));
        }
    }
    let mut nodes = [[0.0; N]; 5];
    nodes[0] = *x0;
    let mut converged = false;
    let mut last = f64::INFINITY;
    for sweep in 0..MAX_SWEEPS {
        fit(cfg, &g, &mut y);
        // g at the nodes of the current trajectory; dg: the change of the node values.
        let mut dg = [[0.0; 2]; 5];
        for j in 1..5 {
            let xj = unshift(prop.at(j * ns / 4, &y), shift);
            let gj = residual(lin, plant, prop, &aff, t0 + h * j as f64 / 4.0, &xj);
            nodes[j] = xj;
            for c in 0..2 {
                dg[j][c] = gj[c] - g[j][c];
                g[j][c] = gj[c];
            }
        }
        stats.evaluations += 4;
        // The sweeps map the node states to themselves: measure the change at every node.
        let dr = combine(&cfg.fit5, &dg);
        let change = (1..5)
            .map(|j| scales.norm(&node_effect(prop, j * ns / 4, &dr)))
            .fold(0.0, f64::max);
        if change <= CONVERGED {
            converged = true;
            break;
        }
        // Diverging, or hopeless for this substep length: give up early.
        if change > last || (sweep >= 1 && error_estimate(cfg, scales, prop, &g) > 1e4) {
            break;
        }
        last = change;
    }
    let err = error_estimate(cfg, scales, prop, &g);
    fit(cfg, &g, &mut y);
    let x_end = unshift(prop.at(ns, &y), shift);
    let event = (1..5).any(|j| regimes_at(plant, &nodes[j]) != regimes);
    Trial {
        y,
        shift,
        x_end,
        err,
        converged,
        event,
    }
}

/// End-state difference between the quartic and the cubic through 0, h/4, 3h/4, h (the
/// cubic's error, an upper estimate of the quartic's), in units of the bound.
fn error_estimate(cfg: &Cfg, scales: &Scales, prop: &Prop, g: &[[f64; 2]; 5]) -> f64 {
    scales.norm(&end_effect(prop, &combine(&cfg.err5, g)))
}

/// Records the last encoder edge of the substep for both encoders: the last dense-output
/// interval whose ends have different counts, then the root of the quintic Hermite
/// interpolant (θ, ω, α at both ends) at the edge angle.
fn edges(
    prop: &Prop,
    trial: &Trial,
    x0: &X,
    ts: f64,
    encoder: &Encoder,
    rigid: bool,
    edge_time: &mut [f64; 2],
) {
    let ns = prop.ns();
    let (y, c) = (&trial.y, trial.shift);
    let x_end = &trial.x_end;
    for (slot, ch) in [(0usize, 0usize), (1, 2)] {
        if rigid && slot == 1 {
            if encoder.count(x0[0]) != encoder.count(x_end[0]) {
                edge_time[1] = edge_time[0];
            }
            continue;
        }
        if encoder.count(x0[ch]) == encoder.count(x_end[ch]) {
            continue;
        }
        // Dense-output states in shifted coordinates; counts of the absolute angle.
        let count = |x: &X| encoder.count(x[ch] + c);
        let mut j = ns;
        let mut xb = prop.at(ns, y);
        let mut xa = prop.at(j - 1, y);
        while count(&xa) == count(&xb) {
            j -= 1;
            xb = xa;
            xa = prop.at(j - 1, y);
        }
        let (ca, cb) = (count(&xa), count(&xb));
        let edge = if cb > ca {
            encoder.angle_of(cb)
        } else {
            encoder.angle_of(cb + 1)
        } - c;
        let (sa, sb) = ((j - 1) as f64 / ns as f64, j as f64 / ns as f64);
        let da = prop.xdot(&xa, y, sa);
        let db = prop.xdot(&xb, y, sb);
        let dtau = prop.h / ns as f64;
        let (pa, va, aa) = (xa[ch] - edge, da[ch] * dtau, da[ch + 1] * dtau * dtau);
        let (pb, vb, ab) = (xb[ch] - edge, db[ch] * dtau, db[ch + 1] * dtau * dtau);
        // Quintic Hermite θ(u) − edge on u ∈ [0, 1] and its derivative.
        let f = |u: f64| -> (f64, f64) {
            let (u2, u3) = (u * u, u * u * u);
            let (u4, u5) = (u3 * u, u3 * u2);
            let v = pa * (1.0 - 10.0 * u3 + 15.0 * u4 - 6.0 * u5)
                + va * (u - 6.0 * u3 + 8.0 * u4 - 3.0 * u5)
                + aa * 0.5 * (u2 - 3.0 * u3 + 3.0 * u4 - u5)
                + pb * (10.0 * u3 - 15.0 * u4 + 6.0 * u5)
                + vb * (-4.0 * u3 + 7.0 * u4 - 3.0 * u5)
                + ab * 0.5 * (u3 - 2.0 * u4 + u5);
            let d = pa * (-30.0 * u2 + 60.0 * u3 - 30.0 * u4)
                + va * (1.0 - 18.0 * u2 + 32.0 * u3 - 15.0 * u4)
                + aa * 0.5 * (2.0 * u - 9.0 * u2 + 12.0 * u3 - 5.0 * u4)
                + pb * (30.0 * u2 - 60.0 * u3 + 30.0 * u4)
                + vb * (-12.0 * u2 + 28.0 * u3 - 15.0 * u4)
                + ab * 0.5 * (3.0 * u2 - 8.0 * u3 + 5.0 * u4);
            (v, d)
        };
        // The last sign change on quarter samples brackets the last crossing; then Newton,
        // kept inside the bracket by bisection.
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        let mut f_hi = pb;
        for q in (1..4).rev() {
            let u = q as f64 / 4.0;
            let fu = f(u).0;
            if (fu < 0.0) != (f_hi < 0.0) {
                lo = u;
                break;
            }
            hi = u;
            f_hi = fu;
        }
        let lo_neg = if lo == 0.0 { pa < 0.0 } else { f_hi >= 0.0 };
        let mut u = 0.5 * (lo + hi);
        for _ in 0..40 {
            let (v, d) = f(u);
            if (v < 0.0) == lo_neg {
                lo = u;
            } else {
                hi = u;
            }
            let mut next = if d != 0.0 { u - v / d } else { f64::NAN };
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            if (next - u).abs() <= 1e-13 || hi - lo <= 1e-13 {
                u = next;
                break;
            }
            u = next;
        }
        edge_time[slot] = ts + ((j - 1) as f64 + u) * dtau;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::amplifier::AmplifierMode;
    use crate::coupling::CouplingParams;
    use crate::random::Gaussian;
    use crate::rig::{RigInput, RigParams};
    use std::path::Path;

    fn plant(p: &RigParams) -> Plant {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../params");
        Plant {
            params: p.clone(),
            load: p.load.as_ref().map(|l| l.build(&dir).unwrap()),
            j1: p.actuator.j,
            j_far: p.far_inertia(),
            ks: p.coupling.stiffness(),
            c: p.coupling.damping(),
            input: RigInput::default(),
        }
    }

    fn variants() -> Vec<RigParams> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../params");
        let mut out = vec![];
        for f in [
            "rig_emulated_load.ron",
            "rig_fan_real_load.ron",
            "rig_real_load.ron",
        ] {
            let base = RigParams::load(&dir.join(f)).unwrap();
            for rigid in [false, true] {
                for voltage in [false, true] {
                    for l in [2.6e-3, 0.0] {
                        let mut p = base.clone();
                        if rigid {
                            p.coupling = CouplingParams::Rigid;
                        }
                        let mode = if voltage {
                            AmplifierMode::Voltage
                        } else {
                            AmplifierMode::Transconductance
                        };
                        p.actuator_amp.mode = mode;
                        if let Some(a) = &mut p.load_motor_amp {
                            a.mode = mode;
                        }
                        p.actuator.l = l;
                        if let Some(m) = &mut p.load_motor {
                            m.l = l;
                        }
                        out.push(p);
                    }
                }
            }
        }
        out
    }

    /// The fast tanh agrees with `f64::tanh` to 4.5e-16 absolute on [−25, 25] (dense
    /// steps, and small arguments down to 1e-12), is odd, and is exact at 0 and beyond 19.1.
    #[test]
    fn fast_tanh_matches_std() {
        let mut worst = 0.0f64;
        let small = (0..120).map(|k| 1e-12 * 1.3f64.powi(k));
        for x in (-2_500_000..=2_500_000)
            .map(|k| k as f64 * 1e-5)
            .chain(small)
        {
            worst = worst.max((tanh(x) - x.tanh()).abs());
            assert_eq!(tanh(-x), -tanh(x));
        }
        assert!(worst <= 4.5e-16, "largest difference {worst:e}");
        assert_eq!((tanh(0.0), tanh(30.0), tanh(-30.0)), (0.0, 1.0, -1.0));
    }

    /// In every regime the classification finds, the right-hand side the exponential method
    /// integrates, M x + w + U g, equals the reference right-hand side `Plant::deriv` (the
    /// one RK4 integrates) to rounding (1e-9 of the largest term).
    #[test]
    fn split_into_linear_part_and_residual_is_exact() {
        let mut rnd = Gaussian::new(5);
        for p in variants() {
            let mut pl = plant(&p);
            let lin = Exponential::new(&pl).cfg.lin;
            for _ in 0..2000 {
                pl.input = RigInput {
                    u1: 3.0 * rnd.sample(),
                    u2: 3.0 * rnd.sample(),
                };
                let mut x = [
                    rnd.sample(),
                    [0.03, 1.0, 300.0][(rnd.sample().abs() * 3.0) as usize % 3] * rnd.sample(),
                    0.0,
                    0.0,
                    4.0 * rnd.sample(),
                    if p.load_motor.is_some() {
                        4.0 * rnd.sample()
                    } else {
                        0.0
                    },
                ];
                if pl.ks.is_some() {
                    x[2] = x[0] + 1e-4 * rnd.sample();
                    x[3] = x[1] + rnd.sample();
                } else {
                    x[2] = x[0];
                    x[3] = x[1];
                }
                let t = rnd.sample().abs();
                let regimes = regimes_at(&pl, &x);
                let lam = slopes(&lin, &mut pl, t, &x);
                let m = matrix(&lin, &pl, regimes, lam);
                let prop = Prop {
                    h: 1e-3,
                    m,
                    lam,
                    cols: vec![],
                };
                let aff = affines(&pl, regimes);
                let g = residual(&lin, &mut pl, &prop, &aff, t, &x);
                let f = pl.deriv(t, &x).0;
                let mut split = [0.0; N];
                for q in 0..N {
                    split[q] = dot(&m[q], &x);
                }
                split[4] += aff[0].di_c;
                if lin.has_m2 {
                    split[5] += aff[1].di_c;
                }
                split[1] += g[0];
                split[3] += g[1];
                for q in 0..N {
                    let scale: f64 = m[q].iter().zip(&x).map(|(a, b)| (a * b).abs()).sum::<f64>()
                        + f[q].abs()
                        + 1.0;
                    assert!(
                        (split[q] - f[q]).abs() <= 1e-9 * scale,
                        "row {q}, regimes {regimes:?}: split {} vs deriv {} (x = {x:?})",
                        split[q],
                        f[q]
                    );
                }
            }
        }
    }
}
