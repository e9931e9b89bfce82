//! The rig plant the simulated-rig driver runs: actuator + amplifier, coupling, and a far
//! side holding a real load, a load motor with its amplifier, or both.
//!
//! # Integration methods
//!
//! [`Rig::step`] holds the inputs over the cycle (zero-order hold) and integrates the state
//! `x = (θ1, ω1, θ2, ω2, i1, i2)` (right-hand side: `Plant::deriv`) with one of two
//! methods ([`IntegratorParams::method`]).
//!
//! ## `Exponential` (default)
//!
//! Each motor + amplifier is piecewise affine (`rig/amp_regime.rs`: linear, current limit,
//! supply compliance), so within a regime `r` the plant is `ẋ = M x + w + U g(x, t)`:
//! `M` holds every linear term (shaft stiffness and damping, viscous friction, the load's
//! viscous part, the electrical and back-EMF terms, the current loop), `w` the held input,
//! and `g ∈ R²` the remaining accelerations of the two inertias — regularised Coulomb
//! friction `T_c tanh(ω/ω_c)` and whatever the load adds beyond its viscous part (fan
//! `B2 ω|ω|`, user loads).
//!
//! 1. **Linear part exact.** Over a substep of length h, with g replaced by a quartic p(t),
//!    the solution is the exponential of an 18×18 augmented matrix (state, inputs,
//!    polynomial coefficients), computed by balanced Padé scaling-and-squaring (nalgebra)
//!    once per (regime, slope level, h) and cached (`rig/exponential.rs`). The 3 kHz shaft
//!    mode, the 2 kHz current loop and the electrical pole cost nothing and carry no phase
//!    or amplitude error (an undamped shaft keeps its energy to 6·10⁻¹⁰ over 10 s: rounding).
//!    Angles are propagated relative to θ1 at the substep start, so rounding scales with the
//!    shaft twist, not with the angle turned.
//! 2. **Stiff friction.** Near zero speed the slope of the Coulomb term reaches
//!    `T_c/ω_c` (a rate of 1.3·10⁵ s⁻¹ on the Pittman rotor). The local slope σ of the
//!    nonlinear torques on each inertia J at the substep start goes into M, rounded to a grid
//!    uniform in ζ = ln(1 + hσ/J) with spacing 0.25 (slopes with hσ/J < 0.28 stay out), and g
//!    carries only the remainder. The fixed-point iteration below then contracts by
//!    ρ ≤ 0.29 at the substep start even when hσ/J ≫ 1, so a motor held by friction is
//!    integrated with long substeps instead of thousands of short ones.
//! 3. **Nonlinear part by collocation.** p interpolates g at the nodes 0, h/4, h/2, 3h/4,
//!    h; the node values come from the exact propagation of the current p (fixed-point
//!    sweeps, started from the last substep's polynomial continued), until a sweep changes
//!    the state at every node by less than half the bound.
//! 4. **Error bound.** The local error of a substep is `∫₀ʰ e^{M(h−s)} U (g − p)(s) ds`
//!    plus what is left of the iteration. For g smooth along the solution,
//!    `|g − p| ≤ 2.96·10⁻⁵ h⁵ max|g⁽⁵⁾|` and the end-state error is at most
//!    `1.29·10⁻⁵ h⁶ max|g⁽⁵⁾| · max_{s≤h}‖e^{Ms}U‖`; the iteration leaves at most
//!    `ρ/(1−ρ)` ≤ 0.4 of its last change. The method does not rely on derivatives of g: it
//!    estimates the error a posteriori as the end-state difference between the quartic and
//!    the cubic through 0, h/4, 3h/4, h (the cubic's error, an upper estimate of the
//!    quartic's for small h) and accepts a substep only if, in every component, that
//!    difference is below `tolerance` (default 1e-10) times full scale: angles ω_fs·dt,
//!    speeds ω_fs = V/Ke, currents i_lim, shaft twist K_t i_lim/K_s (i.e. shaft torque
//!    K_t i_lim). Otherwise the substep is shortened (substeps are dt/2^k, k ≤ 20, and
//!    double again once the estimate is below 1/64 of the bound).
//! 5. **Amplifier limits.** The regime of both amplifiers is checked at the nodes; a change
//!    shortens the substep until the switching instant is inside a substep of dt/2^20
//!    (≈ 1 ns at 1 kHz). Every switch except one is continuous in the derivative, so that
//!    leaves an error of order (dt/2^20)²; the exception, the current of a voltage-mode
//!    amplifier reaching its limit, is put on the limit (what the model does).
//! 6. **Encoder edges.** 8 dense-output points per substep (exact under p); the last interval
//!    with a count change, then the root of the quintic Hermite interpolant (θ, ω, α at both
//!    ends) at the edge angle.
//!
//! Not covered by the estimate: a regime excursion between two nodes (shorter than h/4)
//! and content of g faster than the node spacing that aliases onto a polynomial (the
//! estimate samples g at the nodes only). Neither shows in the tests: on every rig file in
//! `params/`, the method agrees with RK4 at 2000–16000 substeps per cycle to ≤ 6·10⁻⁸ of
//! each signal's range (chirps, steps, load-current reversals, saturating commands), with
//! identical encoder counts (`tests/integrator_accuracy.rs`). Cost: the paper's rig takes
//! 1–3 substeps per cycle while it turns, ≈ 100 short ones in a cycle where a shaft end
//! passes through zero speed (the friction flips within ~20 µs; about as long as one RK4
//! cycle), ≈ 16 per cycle while friction holds it near zero speed and the load model's
//! noisy command kicks it every cycle, and the fan rig 10–40 while the shaft rings (its
//! residual ω|ω| then carries the 3 kHz mode). Figures in `docs/benchmarks.md`.
//! Propagators are computed on first use (≈ 20 µs each), a few per cycle ahead of use, or
//! all at once by [`Rig::prepare`].
//!
//! ## `Rk4` (the reference)
//!
//! Classical fourth-order Runge–Kutta on `n` equal substeps (`rig/rk4.rs`). `n` is chosen
//! automatically from the parameters (unless [`IntegratorParams::substeps`] fixes it) so
//! that
//!
//! * `h·ω ≤ h_omega` (default 0.04) for the fastest oscillatory mode — the torsional mode
//!   `ω_n = √(K_s (1/J1 + 1/J_far))` (≈ 18 600 rad/s, 3 kHz, for the paper's 8 mm × 75 mm
//!   steel shaft) and the electromechanical mode `√(Kt Ke / (L J))`;
//! * `h·λ ≤ h_decay` (default 0.5) for the fastest real rate — R/L, the current-loop
//!   bandwidth 2π f_c, the slope of the regularised Coulomb friction `coulomb/(coulomb_speed·J)`,
//!   the shaft damping `c (1/J1 + 1/J_far)`, and the local slope of the load torque.
//!
//! For the paper's rig at 1 kHz that is ≈ 410–470 substeps per cycle. **Error left**: RK4
//! on an oscillatory mode with `x = h·ω` has a per-step amplitude factor `1 − x⁶/144` and
//! a relative frequency error ≈ `x⁴/120`: at x = 0.04 the energy of an undamped shaft
//! decays by ≈ 6·10⁻¹¹ per substep (≈ 3·10⁻⁴ over 10 s at 3 kHz) and the resonance
//! frequency is off by ≈ 2·10⁻⁸; decaying modes with `h·λ ≤ 0.5` are accurate to ≈ 3·10⁻⁴
//! per substep of the (already decayed) transient. At the kinks of the amplifier limits RK4
//! is only of low order (the error depends on where a kink falls in a substep). The ZOH
//! itself is exact for both methods. The nonlinear regularisations (tanh of Coulomb
//! friction) are model choices, not integration errors.
//!
//! # Rig files
//!
//! A rig file holds a `RigParams(...)` struct. Each of `actuator`, `actuator_amp`,
//! `coupling`, `load_motor`, `load_motor_amp`, `load` and `encoder` is either written inline
//! or given as a string path to a file holding that part (relative to the rig file), e.g.
//! `actuator: "pittman_9232.ron"`. Errors in a referenced file name that file; errors in an
//! inline part name the rig file with the line and column of the field. `load`,
//! `load_motor` and `load_motor_amp` are optional (`implicit_some`: no `Some(..)` needed);
//! `noise` and `integrator` have defaults (`integrator: (method: Rk4)` selects the
//! reference method; `substeps`, `h_omega`, `h_decay` are RK4's, `tolerance` the
//! exponential method's). CSV paths inside a referenced load file are
//! rewritten relative to the rig file's directory, which is the `base_dir` to pass to
//! [`Rig::new`].

use crate::amplifier::{AmplifierMode, AmplifierParams};
use crate::coupling::CouplingParams;
use crate::encoder::{Encoder, EncoderParams};
use crate::load::{Load, LoadSpec};
use crate::motor::MotorParams;
use crate::params::{
    FieldError, ParamError, Validate, from_ron_error, line_col, load_validated, non_negative,
    positive, read_source, ron_options,
};
use crate::random::Gaussian;
use ron::value::RawValue;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod amp_regime;
mod exponential;
mod rk4;
mod shaft;

use exponential::Exponential;
pub use exponential::IntegratorStats;
pub use shaft::{Shaft, Side};

/// Current-sensor noise.
#[derive(Deserialize, Serialize, Clone, Debug, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NoiseParams {
    /// Standard deviation of the measured-current noise, A (0 = off).
    #[serde(default)]
    pub current_std: f64,
    /// Seed of the noise generator.
    #[serde(default)]
    pub seed: u64,
}

fn default_h_omega() -> f64 {
    0.04
}
fn default_h_decay() -> f64 {
    0.5
}
fn default_tolerance() -> f64 {
    1e-10
}

/// How [`Rig::step`] integrates the plant (see the module documentation).
#[derive(Deserialize, Serialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum IntegratorMethod {
    /// Exponential integrator (default): the linear part of each regime exactly (matrix
    /// exponential, cached per parameter set and step length), the nonlinear torques by
    /// collocation on adaptive substeps with a local error bound of `tolerance`.
    #[default]
    Exponential,
    /// Classical RK4 on equal substeps (`substeps`, `h_omega`, `h_decay`): the reference.
    Rk4,
}

/// Integration settings.
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IntegratorParams {
    /// Integration method (default `Exponential`).
    #[serde(default)]
    pub method: IntegratorMethod,
    /// Fixed number of RK4 substeps per `step` (none = automatic); `Rk4` only.
    #[serde(default)]
    pub substeps: Option<u32>,
    /// Largest h·ω for the fastest oscillatory mode (default 0.04); `Rk4` only.
    #[serde(default = "default_h_omega")]
    pub h_omega: f64,
    /// Largest h·λ for the fastest real rate (default 0.5); `Rk4` only.
    #[serde(default = "default_h_decay")]
    pub h_decay: f64,
    /// Local error bound per substep of `Exponential`, as a fraction of full scale
    /// (default 1e-10; see the module documentation for the scales).
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
}

impl Default for IntegratorParams {
    fn default() -> Self {
        IntegratorParams {
            method: IntegratorMethod::default(),
            substeps: None,
            h_omega: default_h_omega(),
            h_decay: default_h_decay(),
            tolerance: default_tolerance(),
        }
    }
}

/// Parameters of the whole rig.
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RigParams {
    /// The actuator motor (drive under test).
    pub actuator: MotorParams,
    /// The actuator's amplifier.
    pub actuator_amp: AmplifierParams,
    /// Shaft between actuator and far side.
    pub coupling: CouplingParams,
    /// The emulator (load) motor on the far side; none when only a real load is fitted.
    #[serde(default)]
    pub load_motor: Option<MotorParams>,
    /// The load motor's amplifier (required with `load_motor`).
    #[serde(default)]
    pub load_motor_amp: Option<AmplifierParams>,
    /// A real load on the far side; none when emulated.
    #[serde(default)]
    pub load: Option<LoadSpec>,
    /// Encoder (same type on both motors).
    pub encoder: EncoderParams,
    /// Current-sensor noise (default off).
    #[serde(default)]
    pub noise: NoiseParams,
    /// Integration settings (default automatic).
    #[serde(default)]
    pub integrator: IntegratorParams,
    /// Whether the shaft is on (default `Coupled`; `Removed` and `Disc` for calibration).
    #[serde(default, skip_serializing_if = "Shaft::is_coupled")]
    pub shaft: Shaft,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, rename = "RigParams")]
struct RigFile<'a> {
    #[serde(borrow)]
    actuator: &'a RawValue,
    #[serde(borrow)]
    actuator_amp: &'a RawValue,
    #[serde(borrow)]
    coupling: &'a RawValue,
    #[serde(borrow, default)]
    load_motor: Option<&'a RawValue>,
    #[serde(borrow, default)]
    load_motor_amp: Option<&'a RawValue>,
    #[serde(borrow, default)]
    load: Option<&'a RawValue>,
    #[serde(borrow)]
    encoder: &'a RawValue,
    #[serde(default)]
    noise: NoiseParams,
    #[serde(default)]
    integrator: IntegratorParams,
    #[serde(default)]
    shaft: Shaft,
}

/// Where a part of a rig file came from.
enum Origin {
    Inline,
    File(PathBuf),
}

/// Parses one part of a rig file: a path string (load and validate that file) or inline.
fn part<T: DeserializeOwned + Validate>(
    raw: &RawValue,
    field: &str,
    src: &str,
    file: &Path,
) -> Result<(T, Origin), ParamError> {
    let text = raw.get_ron();
    let trimmed = text.trim_start();
    let start = (trimmed.as_ptr() as usize)
        .checked_sub(src.as_ptr() as usize)
        .filter(|o| *o <= src.len())
        .unwrap_or(0);
    let (line0, col0) = line_col(src, start);
    let shift = |mut e: ParamError| {
        if e.line == 1 {
            e.column += col0 - 1;
        }
        e.line += line0 - 1;
        e.file = file.to_path_buf();
        e
    };
    if trimmed.starts_with('"') {
        let rel: String = ron_options()
            .from_str(trimmed)
            .map_err(|e| shift(from_ron_error(&e, file)))?;
        let dir = file.parent().unwrap_or(Path::new(""));
        let path = dir.join(&rel);
        if !path.exists() {
            return Err(ParamError::new(
                file,
                line0,
                col0,
                format!(
                    "field `{field}` names the file `{}`, which does not exist; give a path relative to the rig file or the part inline",
                    path.display()
                ),
            ));
        }
        let v: T = load_validated(&path)?;
        Ok((v, Origin::File(PathBuf::from(rel))))
    } else {
        let v: T = ron_options()
            .from_str(trimmed)
            .map_err(|e| shift(from_ron_error(&e, file)))?;
        v.validate()
            .map_err(|e| ParamError::from_field(file, src, &e.within(field)))?;
        Ok((v, Origin::Inline))
    }
}

impl RigParams {
    /// Loads a rig file (parts inline or by relative path, see the module doc) and validates it.
    pub fn load(path: &Path) -> Result<RigParams, ParamError> {
        let src = read_source(path)?;
        Self::parse(&src, path)
    }

    /// Parses rig-file text as if it were the file `path` (referenced parts relative to it).
    pub fn parse(src: &str, path: &Path) -> Result<RigParams, ParamError> {
        let f: RigFile = ron_options()
            .from_str(src)
            .map_err(|e| from_ron_error(&e, path))?;
        let (actuator, _) = part::<MotorParams>(f.actuator, "actuator", src, path)?;
        let (actuator_amp, _) = part::<AmplifierParams>(f.actuator_amp, "actuator_amp", src, path)?;
        let (coupling, _) = part::<CouplingParams>(f.coupling, "coupling", src, path)?;
        let load_motor = f
            .load_motor
            .map(|r| part::<MotorParams>(r, "load_motor", src, path).map(|p| p.0))
            .transpose()?;
        let load_motor_amp = f
            .load_motor_amp
            .map(|r| part::<AmplifierParams>(r, "load_motor_amp", src, path).map(|p| p.0))
            .transpose()?;
        let load = match f.load {
            None => None,
            Some(r) => {
                let (mut l, origin) = part::<LoadSpec>(r, "load", src, path)?;
                if let Origin::File(rel) = origin {
                    l.rebase(rel.parent().unwrap_or(Path::new("")));
                }
                Some(l)
            }
        };
        let (encoder, _) = part::<EncoderParams>(f.encoder, "encoder", src, path)?;
        let p = RigParams {
            actuator,
            actuator_amp,
            coupling,
            load_motor,
            load_motor_amp,
            load,
            encoder,
            noise: f.noise,
            integrator: f.integrator,
            shaft: f.shaft,
        };
        p.validate()
            .map_err(|e| ParamError::from_field(path, src, &e))?;
        Ok(p)
    }

    /// Inertia on the far side of the shaft (load motor + load), kg·m².
    pub fn far_inertia(&self) -> f64 {
        self.load_motor.as_ref().map_or(0.0, |m| m.j)
            + self.load.as_ref().map_or(0.0, |l| l.inertia())
    }

    /// Linear viscous friction on the far side (load motor B + load viscous part), N·m·s/rad.
    pub fn far_viscous(&self) -> f64 {
        self.load_motor.as_ref().map_or(0.0, |m| m.b)
            + self.load.as_ref().map_or(0.0, |l| l.viscous())
    }
}

impl Validate for RigParams {
    fn validate(&self) -> Result<(), FieldError> {
        self.actuator.validate().map_err(|e| e.within("actuator"))?;
        self.actuator_amp
            .validate()
            .map_err(|e| e.within("actuator_amp"))?;
        self.coupling.validate().map_err(|e| e.within("coupling"))?;
        if let Some(m) = &self.load_motor {
            m.validate().map_err(|e| e.within("load_motor"))?;
            if self.load_motor_amp.is_none() {
                return Err(FieldError::new(
                    "load_motor",
                    "needs a `load_motor_amp` amplifier as well; add one or remove the load motor",
                ));
            }
        }
        if let Some(a) = &self.load_motor_amp {
            a.validate().map_err(|e| e.within("load_motor_amp"))?;
        }
        if let Some(l) = &self.load {
            l.validate().map_err(|e| e.within("load"))?;
        }
        self.encoder.validate().map_err(|e| e.within("encoder"))?;
        non_negative(
            "noise.current_std",
            self.noise.current_std,
            "noise std in A",
        )?;
        positive(
            "integrator.h_omega",
            self.integrator.h_omega,
            "h·ω bound (e.g. 0.04)",
        )?;
        positive(
            "integrator.h_decay",
            self.integrator.h_decay,
            "h·λ bound (e.g. 0.5)",
        )?;
        let tol = self.integrator.tolerance;
        if !(tol.is_finite() && tol > 0.0 && tol < 1e-2) {
            return Err(FieldError::new(
                "integrator.tolerance",
                format!("must be a fraction of full scale in (0, 0.01), e.g. 1e-10, got {tol}"),
            ));
        }
        if self.integrator.substeps.is_some() && self.integrator.method != IntegratorMethod::Rk4 {
            return Err(FieldError::new(
                "integrator.substeps",
                "applies to `method: Rk4` only; add `method: Rk4` or remove `substeps`",
            ));
        }
        if self.integrator.substeps == Some(0) {
            return Err(FieldError::new(
                "integrator.substeps",
                "must be at least 1 (or omitted for automatic), got 0",
            ));
        }
        self.shaft.validate(self)?;
        let far = self.far_inertia();
        if self.coupling.stiffness().is_some() && far <= 0.0 {
            return Err(FieldError::new(
                "coupling",
                "is flexible but the far side has no inertia; add a load with inertia or a load motor, or use `Rigid`",
            ));
        }
        Ok(())
    }
}

/// Inputs held over one cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RigInput {
    /// Voltage at the actuator amplifier input, V.
    pub u1: f64,
    /// Voltage at the load-motor amplifier input, V (ignored without a load motor).
    pub u2: f64,
}

/// Sensor readings at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RigSensors {
    /// Model time, s.
    pub t: f64,
    /// Actuator encoder count, floor(θ1/q).
    pub count1: i64,
    /// Far-side (load motor) encoder count, floor(θ2/q).
    pub count2: i64,
    /// True actuator angle, rad.
    pub theta1: f64,
    /// True actuator speed, rad/s.
    pub omega1: f64,
    /// True far-side angle, rad.
    pub theta2: f64,
    /// True far-side speed, rad/s.
    pub omega2: f64,
    /// Measured actuator current (with noise), A.
    pub i1: f64,
    /// Measured load-motor current (with noise), A (0 without a load motor).
    pub i2: f64,
    /// True actuator torque Kt·i1, N·m.
    pub torque1: f64,
    /// True load-motor torque Kt2·i2, N·m.
    pub torque2: f64,
    /// Torque transmitted by the shaft to the far side, N·m.
    pub shaft_torque: f64,
    /// Time of the last actuator encoder edge, s (0 before the first).
    pub edge_time1: f64,
    /// Time of the last far-side encoder edge, s (0 before the first).
    pub edge_time2: f64,
}

/// The integrated state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RigState {
    /// Actuator angle, rad.
    pub theta1: f64,
    /// Actuator speed, rad/s.
    pub omega1: f64,
    /// Far-side angle, rad (equals θ1 with a rigid coupling).
    pub theta2: f64,
    /// Far-side speed, rad/s.
    pub omega2: f64,
    /// Actuator current state, A.
    pub i1: f64,
    /// Load-motor current state, A.
    pub i2: f64,
}

pub(crate) type X = [f64; 6];

/// Torque-producing current and di/dt for one motor + amplifier.
pub(crate) fn electrical(
    m: &MotorParams,
    a: &AmplifierParams,
    u: f64,
    i: f64,
    omega: f64,
) -> (f64, f64) {
    let v = a.supply_v.min(m.u_max);
    let lim = a.i_limit.min(m.i_max);
    match a.mode {
        AmplifierMode::Transconductance => {
            let rate = a.omega_c() * (a.current_command(u, m.i_max) - i);
            if m.l > 0.0 {
                let emf = m.r * i + m.ke * omega;
                let lo = (-v - emf) / m.l;
                let hi = (v - emf) / m.l;
                (i, rate.max(lo).min(hi))
            } else {
                let lo = (-v - m.ke * omega) / m.r;
                let hi = (v - m.ke * omega) / m.r;
                (i.max(lo).min(hi), rate)
            }
        }
        AmplifierMode::Voltage => {
            let uu = a.voltage_command(u, m.u_max);
            if m.l > 0.0 {
                let mut di = (uu - m.r * i - m.ke * omega) / m.l;
                if (i >= lim && di > 0.0) || (i <= -lim && di < 0.0) {
                    di = 0.0;
                }
                (i.clamp(-lim, lim), di)
            } else {
                (((uu - m.ke * omega) / m.r).clamp(-lim, lim), 0.0)
            }
        }
    }
}

/// The continuous model: parameters, the built load and the inputs held over the cycle;
/// [`Plant::deriv`] is the right-hand side both integrators integrate.
pub(crate) struct Plant {
    pub(crate) params: RigParams,
    pub(crate) load: Option<Box<dyn Load + Send>>,
    pub(crate) j1: f64,
    pub(crate) j_far: f64,
    pub(crate) ks: Option<f64>,
    pub(crate) c: f64,
    pub(crate) input: RigInput,
}

impl Plant {
    /// Derivative of the state and the shaft torque (N·m) at time `t`.
    pub(crate) fn deriv(&mut self, t: f64, x: &X) -> (X, f64) {
        let p = &self.params;
        let (i1, di1) = electrical(&p.actuator, &p.actuator_amp, self.input.u1, x[4], x[1]);
        let t1 = p.actuator.kt * i1 - p.actuator.friction(x[1]);
        let (mut t2, mut di2) = (0.0, 0.0);
        if let (Some(m), Some(a)) = (&p.load_motor, &p.load_motor_amp) {
            let (i2, d) = electrical(m, a, self.input.u2, x[5], x[3]);
            t2 = m.kt * i2 - m.friction(x[3]);
            di2 = d;
        }
        let tl = match &mut self.load {
            Some(l) => l.torque(t, x[2], x[3]),
            None => 0.0,
        };
        match self.ks {
            Some(ks) => {
                let ts = ks * (x[0] - x[2]) + self.c * (x[1] - x[3]);
                (
                    [
                        x[1],
                        (t1 - ts) / self.j1,
                        x[3],
                        (ts + t2 - tl) / self.j_far,
                        di1,
                        di2,
                    ],
                    ts,
                )
            }
            None => {
                let a = (t1 + t2 - tl) / (self.j1 + self.j_far);
                // Torque the shaft passes to the far side: J_far α − (motor torque − load).
                let ts = self.j_far * a - t2 + tl;
                ([x[1], a, x[1], a, di1, di2], ts)
            }
        }
    }
}

/// The simulated rig.
pub struct Rig {
    /// The parameters as given (the plant's are the actuator side's when the shaft is off).
    params: RigParams,
    /// The far side, integrated on its own when the shaft is off (`Removed`, `Disc`).
    free: Option<Box<Rig>>,
    plant: Plant,
    encoder: Encoder,
    h_static: f64,
    x: X,
    t: f64,
    edge_time: [f64; 2],
    noise: Gaussian,
    exponential: Option<Box<Exponential>>,
}

impl std::fmt::Debug for Rig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rig")
            .field("t", &self.t)
            .field("state", &self.state())
            .finish_non_exhaustive()
    }
}

impl Rig {
    /// Builds the rig at rest at t = 0; `base_dir` resolves relative CSV paths of loads.
    pub fn new(params: &RigParams, base_dir: &Path) -> Result<Rig, ParamError> {
        params
            .validate()
            .map_err(|e| ParamError::new(Path::new("<rig parameters>"), 1, 1, e.to_string()))?;
        if !params.shaft.is_coupled() {
            // Two rigs, each coupled to nothing but its own disc and load.
            let (a, b) = shaft::free_sides(params);
            let mut rig = Rig::new(&a, base_dir)?;
            rig.free = b
                .map(|b| Rig::new(&b, base_dir).map(Box::new))
                .transpose()?;
            rig.params = params.clone();
            return Ok(rig);
        }
        let load = params
            .load
            .as_ref()
            .map(|l| l.build(base_dir))
            .transpose()?;
        let plant = Plant {
            params: params.clone(),
            load,
            j1: params.actuator.j,
            j_far: params.far_inertia(),
            ks: params.coupling.stiffness(),
            c: params.coupling.damping(),
            input: RigInput::default(),
        };
        let exponential = match params.integrator.method {
            IntegratorMethod::Exponential => Some(Box::new(Exponential::new(&plant))),
            IntegratorMethod::Rk4 => None,
        };
        Ok(Rig {
            params: params.clone(),
            free: None,
            h_static: rk4::static_step(&plant),
            plant,
            encoder: Encoder::new(&params.encoder),
            x: [0.0; 6],
            t: 0.0,
            edge_time: [0.0; 2],
            noise: Gaussian::new(params.noise.seed),
            exponential,
        })
    }

    /// The integration method in use.
    pub fn method(&self) -> IntegratorMethod {
        self.params.integrator.method
    }

    /// Number of substeps RK4 uses for `step(.., dt)` from the current state (what
    /// `method: Rk4` does; the exponential method chooses its own, see [`Rig::stats`]).
    pub fn substeps(&self, dt: f64) -> u32 {
        let n = rk4::substeps(&self.plant, self.h_static, &self.x, dt);
        self.free.as_ref().map_or(n, |f| n.max(f.substeps(dt)))
    }

    /// Computes now the propagators the exponential method would otherwise compute over its
    /// first cycles of `dt` (s) (the linear and single-limit regimes at every substep level,
    /// and the rig at rest: ≈ 20 µs each, ≈ 2 ms in all for the paper's rig); optional, for
    /// drivers that want no first-use cost in the cycle loop. Does nothing with RK4.
    pub fn prepare(&mut self, dt: f64) {
        if let Some(e) = &mut self.exponential {
            e.prepare(&self.plant, dt);
        }
        if let Some(f) = &mut self.free {
            f.prepare(dt);
        }
    }

    /// Work counters of the exponential method since the rig was built (zero with RK4; the
    /// actuator side's only when the shaft is off).
    pub fn stats(&self) -> IntegratorStats {
        self.exponential
            .as_ref()
            .map_or_else(IntegratorStats::default, |e| e.stats)
    }

    /// Advances by `dt` (s) with `input` held (ZOH); deterministic.
    pub fn step(&mut self, input: &RigInput, dt: f64) {
        if let Some(f) = &mut self.free {
            f.step(
                &RigInput {
                    u1: input.u2,
                    u2: 0.0,
                },
                dt,
            );
        }
        self.plant.input = *input;
        if dt <= 0.0 {
            return;
        }
        let t0 = self.t;
        match &mut self.exponential {
            Some(e) => e.step(
                &mut self.plant,
                &self.encoder,
                &mut self.x,
                t0,
                dt,
                &mut self.edge_time,
            ),
            None => {
                let n = self.substeps(dt);
                rk4::step(
                    &mut self.plant,
                    &self.encoder,
                    &mut self.x,
                    t0,
                    dt,
                    n,
                    &mut self.edge_time,
                );
            }
        }
        self.t = t0 + dt;
        // L = 0 in voltage mode: keep the algebraic current in the state for sensing.
        let p = &self.plant.params;
        self.x[4] = electrical(&p.actuator, &p.actuator_amp, input.u1, self.x[4], self.x[1]).0;
        if let (Some(m), Some(a)) = (&p.load_motor, &p.load_motor_amp) {
            self.x[5] = electrical(m, a, input.u2, self.x[5], self.x[3]).0;
        }
    }

    /// Samples the sensors at the current time (noise drawn from the seeded generator).
    pub fn sense(&mut self) -> RigSensors {
        if !self.params.shaft.is_coupled() {
            return self.sense_free();
        }
        let x = self.x;
        let (_, ts) = self.plant.deriv(self.t, &x);
        let p = &self.plant.params;
        let input = self.plant.input;
        let i1 = electrical(&p.actuator, &p.actuator_amp, input.u1, x[4], x[1]).0;
        let (i2, kt2) = match (&p.load_motor, &p.load_motor_amp) {
            (Some(m), Some(a)) => (electrical(m, a, input.u2, x[5], x[3]).0, m.kt),
            _ => (0.0, 0.0),
        };
        let std = p.noise.current_std;
        let (n1, n2) = if std > 0.0 {
            (std * self.noise.sample(), std * self.noise.sample())
        } else {
            (0.0, 0.0)
        };
        let has_m2 = p.load_motor.is_some();
        RigSensors {
            t: self.t,
            count1: self.encoder.count(x[0]),
            count2: self.encoder.count(x[2]),
            theta1: x[0],
            omega1: x[1],
            theta2: x[2],
            omega2: x[3],
            i1: i1 + n1,
            i2: if has_m2 { i2 + n2 } else { 0.0 },
            torque1: p.actuator.kt * i1,
            torque2: kt2 * i2,
            shaft_torque: ts,
            edge_time1: self.edge_time[0],
            edge_time2: self.edge_time[1],
        }
    }

    /// The sensors with the shaft off: the actuator side's, and the far side's from its own
    /// rig (no shaft torque).
    fn sense_free(&mut self) -> RigSensors {
        let mut s = self.sense_side();
        s.shaft_torque = 0.0;
        if let Some(f) = &mut self.free {
            let b = f.sense_side();
            s.count2 = b.count1;
            s.theta2 = b.theta1;
            s.omega2 = b.omega1;
            s.i2 = b.i1;
            s.torque2 = b.torque1;
            s.edge_time2 = b.edge_time1;
        } else {
            (s.count2, s.theta2, s.omega2, s.edge_time2) = (0, 0.0, 0.0, 0.0);
        }
        s
    }

    /// The sensors of this rig's own plant (one side when the shaft is off).
    fn sense_side(&mut self) -> RigSensors {
        let free = self.free.take();
        let shaft = std::mem::take(&mut self.params.shaft);
        let s = self.sense();
        self.params.shaft = shaft;
        self.free = free;
        s
    }

    /// Model time, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The parameters.
    pub fn params(&self) -> &RigParams {
        &self.params
    }

    /// The encoder model (both motors).
    pub fn encoder(&self) -> &Encoder {
        &self.encoder
    }

    /// The current state.
    pub fn state(&self) -> RigState {
        let x = self.x;
        match &self.free {
            None if self.params.shaft.is_coupled() => RigState {
                theta1: x[0],
                omega1: x[1],
                theta2: x[2],
                omega2: x[3],
                i1: x[4],
                i2: x[5],
            },
            far => {
                let b = far.as_ref().map_or([0.0; 6], |f| f.x);
                RigState {
                    theta1: x[0],
                    omega1: x[1],
                    theta2: b[0],
                    omega2: b[1],
                    i1: x[4],
                    i2: b[4],
                }
            }
        }
    }

    /// Sets the state (with a rigid coupling θ2/ω2 are forced equal to θ1/ω1).
    pub fn set_state(&mut self, s: RigState) {
        if !self.params.shaft.is_coupled() {
            self.x = [s.theta1, s.omega1, s.theta1, s.omega1, s.i1, 0.0];
            if let Some(e) = &mut self.exponential {
                e.reset();
            }
            if let Some(f) = &mut self.free {
                f.set_state(RigState {
                    theta1: s.theta2,
                    omega1: s.omega2,
                    theta2: s.theta2,
                    omega2: s.omega2,
                    i1: s.i2,
                    i2: 0.0,
                });
            }
            return;
        }
        self.x = [s.theta1, s.omega1, s.theta2, s.omega2, s.i1, s.i2];
        if self.plant.ks.is_none() {
            self.x[2] = s.theta1;
            self.x[3] = s.omega1;
        }
        if let Some(e) = &mut self.exponential {
            e.reset();
        }
    }

    /// Inertia of the actuator side, kg·m².
    pub fn actuator_inertia(&self) -> f64 {
        self.plant.j1
    }

    /// Inertia of the far side (load motor + load), kg·m²; with the shaft off, what turns
    /// with the load motor.
    pub fn far_inertia(&self) -> f64 {
        match &self.free {
            Some(f) => f.plant.j1 + f.plant.j_far,
            None => self.plant.j_far,
        }
    }

    /// Mechanical energy ½J1ω1² + ½J_far ω2² + ½K_s(θ1−θ2)², J.
    pub fn energy(&self) -> f64 {
        let far = self.free.as_ref().map_or(0.0, |f| f.energy());
        far + self.energy_side()
    }

    fn energy_side(&self) -> f64 {
        let x = self.x;
        let (j1, j_far) = (self.plant.j1, self.plant.j_far);
        match self.plant.ks {
            Some(ks) => {
                0.5 * j1 * x[1] * x[1]
                    + 0.5 * j_far * x[3] * x[3]
                    + 0.5 * ks * (x[0] - x[2]).powi(2)
            }
            None => 0.5 * (j1 + j_far) * x[1] * x[1],
        }
    }
}
