//! Mechanical loads on the far side of the shaft.
//!
//! Sign convention: [`Load::torque`] is the resisting torque *excluding* the inertial term
//! J·α; positive opposes positive motion (it acts towards negative θ). Loads compose by
//! summing torques and inertias ([`LoadSpec::Sum`]).

use crate::params::{
    FieldError, ParamError, Validate, finite, load_validated, non_negative, positive, resolve,
};
use crate::table::Table;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// A mechanical load seen by the shaft.
pub trait Load {
    /// Inertia of the load, kg·m².
    fn inertia(&self) -> f64;
    /// Resisting torque at time `t` (s), angle `theta` (rad), speed `omega` (rad/s), N·m,
    /// excluding J·α; positive opposes positive motion.
    fn torque(&mut self, t: f64, theta: f64, omega: f64) -> f64;
    /// Local slope dT/dω at `omega`, N·m·s/rad (≥ 0); used to choose integration substeps.
    fn damping(&self, _omega: f64) -> f64 {
        0.0
    }
}

fn default_stribeck_speed() -> f64 {
    0.1
}
fn default_smooth_speed() -> f64 {
    0.01
}
fn default_rho() -> f64 {
    1.2
}
fn default_g() -> f64 {
    9.81
}
fn default_strokes() -> u32 {
    4
}
fn default_wheel_smooth() -> f64 {
    0.01
}

/// An active (externally excited) load torque, in the [`Load`] sign convention
/// (positive = acting towards negative θ, i.e. braking positive motion).
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub enum ActiveTorque {
    /// A constant load torque, N·m.
    Constant {
        /// Torque, N·m.
        torque: f64,
    },
    /// `offset + amplitude·sin(2π f t + phase)`, N·m.
    Sine {
        /// Amplitude, N·m.
        amplitude: f64,
        /// Frequency, Hz.
        freq_hz: f64,
        /// Phase, degrees.
        #[serde(default)]
        phase_deg: f64,
        /// Mean torque, N·m.
        #[serde(default)]
        offset: f64,
    },
    /// A pulsating engine-like *driving* torque `T_e(θ) = mean + amplitude·cos(n θ + phase)`
    /// with `n = 2·cylinders/strokes` firings per revolution; the load torque is −T_e.
    Engine {
        /// Mean driving torque, N·m.
        mean: f64,
        /// Pulsation amplitude, N·m.
        amplitude: f64,
        /// Number of cylinders (≥ 1).
        cylinders: u32,
        /// Strokes per cycle, 2 or 4 (default 4).
        #[serde(default = "default_strokes")]
        strokes: u32,
        /// Crank phase, degrees.
        #[serde(default)]
        phase_deg: f64,
    },
    /// Load torque vs time from a CSV file (columns: t in s, torque in N·m), linear interpolation.
    Table {
        /// CSV path, relative to the referencing file's directory.
        path: PathBuf,
        /// Repeat the table.
        #[serde(default)]
        periodic: bool,
    },
}

/// A load specification (RON).
#[derive(Deserialize, Serialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub enum LoadSpec {
    /// Passive linear load, eq. 1: `T_L = J dω/dt + B ω`.
    Inertia {
        /// Inertia, kg·m².
        j: f64,
        /// Viscous friction, N·m·s/rad.
        b: f64,
    },
    /// Fan, eq. 2: `T_L = J dω/dt + B1 ω + B2 ω|ω|`.
    Fan {
        /// Inertia, kg·m².
        j: f64,
        /// Linear viscous coefficient, N·m·s/rad.
        b1: f64,
        /// Quadratic coefficient, N·m·s²/rad².
        b2: f64,
    },
    /// Coulomb + Stribeck + viscous friction (no inertia):
    /// `T = (coulomb + stribeck·e^{−(ω/stribeck_speed)²})·tanh(ω/smooth_speed) + viscous·ω`.
    Friction {
        /// Coulomb torque, N·m.
        coulomb: f64,
        /// Extra breakaway torque at zero speed above Coulomb, N·m (default 0).
        #[serde(default)]
        stribeck: f64,
        /// Stribeck speed, rad/s (default 0.1).
        #[serde(default = "default_stribeck_speed")]
        stribeck_speed: f64,
        /// Viscous coefficient, N·m·s/rad (default 0).
        #[serde(default)]
        viscous: f64,
        /// Regularisation speed of the sign function, rad/s (default 0.01).
        #[serde(default = "default_smooth_speed")]
        smooth_speed: f64,
    },
    /// An active load torque (no inertia; add one with `Sum`).
    Active(ActiveTorque),
    /// A wheel driving a vehicle (direct drive, the worked example of a user load): road load
    /// `F = ½ρ·cd_a·v|v| + crr·m·g·cos(grade)·tanh(v/smooth_speed) + m·g·sin(grade)` at
    /// `v = ω·radius`, torque `F·radius`; inertia `j_wheel + m·radius²`.
    Wheel {
        /// Wheel radius, m.
        radius: f64,
        /// Vehicle mass carried by this wheel, kg.
        mass: f64,
        /// Drag area C_d·A, m².
        cd_a: f64,
        /// Rolling-resistance coefficient C_rr.
        crr: f64,
        /// Air density, kg/m³ (default 1.2).
        #[serde(default = "default_rho")]
        rho: f64,
        /// Gravity, m/s² (default 9.81).
        #[serde(default = "default_g")]
        g: f64,
        /// Road grade, rad (default 0).
        #[serde(default)]
        grade: f64,
        /// Wheel inertia, kg·m² (default 0).
        #[serde(default)]
        j_wheel: f64,
        /// Regularisation speed of rolling resistance, m/s (default 0.01).
        #[serde(default = "default_wheel_smooth")]
        smooth_speed: f64,
    },
    /// Sum of loads (torques and inertias add).
    Sum(Vec<LoadSpec>),
}

/// Linear passive load (eq. 1).
#[derive(Clone, Debug)]
pub struct InertiaLoad {
    /// Inertia, kg·m².
    pub j: f64,
    /// Viscous friction, N·m·s/rad.
    pub b: f64,
}

impl Load for InertiaLoad {
    fn inertia(&self) -> f64 {
        self.j
    }
    fn torque(&mut self, _t: f64, _theta: f64, omega: f64) -> f64 {
        self.b * omega
    }
    fn damping(&self, _omega: f64) -> f64 {
        self.b
    }
}

/// Fan load (eq. 2).
#[derive(Clone, Debug)]
pub struct FanLoad {
    /// Inertia, kg·m².
    pub j: f64,
    /// Linear coefficient, N·m·s/rad.
    pub b1: f64,
    /// Quadratic coefficient, N·m·s²/rad².
    pub b2: f64,
}

impl FanLoad {
    /// Steady speed (rad/s) under a constant driving torque `torque` (N·m) with extra linear
    /// friction `b_extra` (N·m·s/rad): the positive root of `b2 ω² + (b1+b_extra) ω − T = 0`.
    pub fn steady_speed(&self, torque: f64, b_extra: f64) -> f64 {
        let b1 = self.b1 + b_extra;
        if self.b2 == 0.0 {
            return torque / b1;
        }
        let s = torque.signum();
        s * (-b1 + (b1 * b1 + 4.0 * self.b2 * torque.abs()).sqrt()) / (2.0 * self.b2)
    }
}

impl Load for FanLoad {
    fn inertia(&self) -> f64 {
        self.j
    }
    fn torque(&mut self, _t: f64, _theta: f64, omega: f64) -> f64 {
        self.b1 * omega + self.b2 * omega * omega.abs()
    }
    fn damping(&self, omega: f64) -> f64 {
        self.b1 + 2.0 * self.b2 * omega.abs()
    }
}

/// Coulomb + Stribeck + viscous friction.
#[derive(Clone, Debug)]
pub struct FrictionLoad {
    /// Coulomb torque, N·m.
    pub coulomb: f64,
    /// Breakaway excess, N·m.
    pub stribeck: f64,
    /// Stribeck speed, rad/s.
    pub stribeck_speed: f64,
    /// Viscous coefficient, N·m·s/rad.
    pub viscous: f64,
    /// Regularisation speed, rad/s.
    pub smooth_speed: f64,
}

impl Load for FrictionLoad {
    fn inertia(&self) -> f64 {
        0.0
    }
    fn torque(&mut self, _t: f64, _theta: f64, omega: f64) -> f64 {
        let r = omega / self.stribeck_speed;
        (self.coulomb + self.stribeck * (-r * r).exp()) * (omega / self.smooth_speed).tanh()
            + self.viscous * omega
    }
    fn damping(&self, _omega: f64) -> f64 {
        (self.coulomb + self.stribeck) / self.smooth_speed + self.viscous
    }
}

/// An active load torque.
#[derive(Clone, Debug)]
pub struct ActiveLoad {
    kind: ActiveKind,
}

#[derive(Clone, Debug)]
enum ActiveKind {
    Constant(f64),
    Sine { a: f64, w: f64, p: f64, o: f64 },
    Engine { mean: f64, a: f64, n: f64, p: f64 },
    Table(Table),
}

impl Load for ActiveLoad {
    fn inertia(&self) -> f64 {
        0.0
    }
    fn torque(&mut self, t: f64, theta: f64, _omega: f64) -> f64 {
        match &mut self.kind {
            ActiveKind::Constant(c) => *c,
            ActiveKind::Sine { a, w, p, o } => *o + *a * (*w * t + *p).sin(),
            ActiveKind::Engine { mean, a, n, p } => -(*mean + *a * (*n * theta + *p).cos()),
            ActiveKind::Table(tab) => tab.value(t),
        }
    }
}

/// Road load of a wheel.
#[derive(Clone, Debug)]
pub struct WheelLoad {
    radius: f64,
    mass: f64,
    cd_a: f64,
    crr: f64,
    rho: f64,
    g: f64,
    grade: f64,
    j_wheel: f64,
    smooth_speed: f64,
}

impl WheelLoad {
    /// Road-load force at vehicle speed `v` (m/s), N.
    pub fn force(&self, v: f64) -> f64 {
        0.5 * self.rho * self.cd_a * v * v.abs()
            + self.crr * self.mass * self.g * self.grade.cos() * (v / self.smooth_speed).tanh()
            + self.mass * self.g * self.grade.sin()
    }
}

impl Load for WheelLoad {
    fn inertia(&self) -> f64 {
        self.j_wheel + self.mass * self.radius * self.radius
    }
    fn torque(&mut self, _t: f64, _theta: f64, omega: f64) -> f64 {
        self.force(omega * self.radius) * self.radius
    }
    fn damping(&self, omega: f64) -> f64 {
        let r2 = self.radius * self.radius;
        r2 * (self.rho * self.cd_a * (omega * self.radius).abs()
            + self.crr * self.mass * self.g / self.smooth_speed)
    }
}

/// A sum of loads.
pub struct SumLoad {
    /// The parts.
    pub parts: Vec<Box<dyn Load + Send>>,
}

impl Load for SumLoad {
    fn inertia(&self) -> f64 {
        self.parts.iter().map(|p| p.inertia()).sum()
    }
    fn torque(&mut self, t: f64, theta: f64, omega: f64) -> f64 {
        self.parts
            .iter_mut()
            .map(|p| p.torque(t, theta, omega))
            .sum()
    }
    fn damping(&self, omega: f64) -> f64 {
        self.parts.iter().map(|p| p.damping(omega)).sum()
    }
}

impl LoadSpec {
    /// Builds the load; `base_dir` resolves relative CSV paths.
    pub fn build(&self, base_dir: &Path) -> Result<Box<dyn Load + Send>, ParamError> {
        Ok(match self {
            LoadSpec::Inertia { j, b } => Box::new(InertiaLoad { j: *j, b: *b }),
            LoadSpec::Fan { j, b1, b2 } => Box::new(FanLoad {
                j: *j,
                b1: *b1,
                b2: *b2,
            }),
            LoadSpec::Friction {
                coulomb,
                stribeck,
                stribeck_speed,
                viscous,
                smooth_speed,
            } => Box::new(FrictionLoad {
                coulomb: *coulomb,
                stribeck: *stribeck,
                stribeck_speed: *stribeck_speed,
                viscous: *viscous,
                smooth_speed: *smooth_speed,
            }),
            LoadSpec::Active(a) => Box::new(ActiveLoad {
                kind: match a {
                    ActiveTorque::Constant { torque } => ActiveKind::Constant(*torque),
                    ActiveTorque::Sine {
                        amplitude,
                        freq_hz,
                        phase_deg,
                        offset,
                    } => ActiveKind::Sine {
                        a: *amplitude,
                        w: 2.0 * PI * freq_hz,
                        p: phase_deg.to_radians(),
                        o: *offset,
                    },
                    ActiveTorque::Engine {
                        mean,
                        amplitude,
                        cylinders,
                        strokes,
                        phase_deg,
                    } => ActiveKind::Engine {
                        mean: *mean,
                        a: *amplitude,
                        n: 2.0 * *cylinders as f64 / *strokes as f64,
                        p: phase_deg.to_radians(),
                    },
                    ActiveTorque::Table { path, periodic } => {
                        ActiveKind::Table(Table::from_csv(&resolve(base_dir, path), 1, *periodic)?)
                    }
                },
            }),
            LoadSpec::Wheel {
                radius,
                mass,
                cd_a,
                crr,
                rho,
                g,
                grade,
                j_wheel,
                smooth_speed,
            } => Box::new(WheelLoad {
                radius: *radius,
                mass: *mass,
                cd_a: *cd_a,
                crr: *crr,
                rho: *rho,
                g: *g,
                grade: *grade,
                j_wheel: *j_wheel,
                smooth_speed: *smooth_speed,
            }),
            LoadSpec::Sum(v) => Box::new(SumLoad {
                parts: v
                    .iter()
                    .map(|p| p.build(base_dir))
                    .collect::<Result<_, _>>()?,
            }),
        })
    }

    /// Inertia of the load, kg·m².
    pub fn inertia(&self) -> f64 {
        match self {
            LoadSpec::Inertia { j, .. } | LoadSpec::Fan { j, .. } => *j,
            LoadSpec::Friction { .. } | LoadSpec::Active(_) => 0.0,
            LoadSpec::Wheel {
                radius,
                mass,
                j_wheel,
                ..
            } => j_wheel + mass * radius * radius,
            LoadSpec::Sum(v) => v.iter().map(|l| l.inertia()).sum(),
        }
    }

    /// Linear viscous coefficient of the load, N·m·s/rad (B of eq. 1, B1 of eq. 2; the
    /// `viscous` part of friction; sums add). Used for linearised transfer functions.
    pub fn viscous(&self) -> f64 {
        match self {
            LoadSpec::Inertia { b, .. } => *b,
            LoadSpec::Fan { b1, .. } => *b1,
            LoadSpec::Friction { viscous, .. } => *viscous,
            LoadSpec::Active(_) | LoadSpec::Wheel { .. } => 0.0,
            LoadSpec::Sum(v) => v.iter().map(|l| l.viscous()).sum(),
        }
    }

    /// Rewrites relative CSV paths as `dir.join(path)` (used when a load file in another
    /// directory is referenced from a rig file).
    pub fn rebase(&mut self, dir: &Path) {
        match self {
            LoadSpec::Active(ActiveTorque::Table { path, .. }) if path.is_relative() => {
                *path = dir.join(&*path);
            }
            LoadSpec::Sum(v) => v.iter_mut().for_each(|l| l.rebase(dir)),
            _ => {}
        }
    }
}

impl LoadSpec {
    /// The numeric fields of the spec by name, as `hil set` names them: a variant's own
    /// fields (`j`, `b1`, ...); inside `Sum`, `k.field` for the k-th part (0-based).
    pub fn fields(&self) -> Vec<(String, f64)> {
        fn walk(v: &serde_json::Value, prefix: &str, out: &mut Vec<(String, f64)>) {
            // A variant is `{"Name": {fields}}`; a sum `{"Sum": [parts]}`.
            if let Some((_, body)) = v.as_object().and_then(|o| o.iter().next()) {
                match body {
                    serde_json::Value::Object(fields) => {
                        for (k, x) in fields {
                            if let Some(f) = x.as_f64() {
                                out.push((format!("{prefix}{k}"), f));
                            }
                        }
                    }
                    serde_json::Value::Array(parts) => {
                        for (i, p) in parts.iter().enumerate() {
                            walk(p, &format!("{prefix}{i}."), out);
                        }
                    }
                    _ => {}
                }
            }
        }
        let mut out = Vec::new();
        if let Ok(v) = serde_json::to_value(self) {
            walk(&v, "", &mut out);
        }
        out
    }

    /// The spec with field `name` (as [`LoadSpec::fields`] names it) set to `value`, checked;
    /// else what is wrong, with the valid names.
    pub fn with_field(&self, name: &str, value: f64) -> Result<LoadSpec, String> {
        fn set(v: &mut serde_json::Value, path: &[&str], value: f64) -> bool {
            let Some(body) = v.as_object_mut().and_then(|o| o.values_mut().next()) else {
                return false;
            };
            match path {
                [field] => match body.as_object_mut().and_then(|o| o.get_mut(*field)) {
                    Some(f) if f.is_number() => {
                        *f = serde_json::json!(value);
                        true
                    }
                    _ => false,
                },
                [index, rest @ ..] => match (index.parse::<usize>(), body.as_array_mut()) {
                    (Ok(i), Some(parts)) => parts.get_mut(i).is_some_and(|p| set(p, rest, value)),
                    _ => false,
                },
                [] => false,
            }
        }
        let mut v = serde_json::to_value(self).map_err(|e| e.to_string())?;
        let path: Vec<&str> = name.split('.').collect();
        if !set(&mut v, &path, value) {
            let names: Vec<_> = self
                .fields()
                .into_iter()
                .map(|(n, _)| format!("`{n}`"))
                .collect();
            return Err(format!(
                "the load has no field `{name}`; its fields are {}",
                names.join(", ")
            ));
        }
        let spec: LoadSpec = serde_json::from_value(v).map_err(|e| e.to_string())?;
        spec.validate().map_err(|e| e.to_string())?;
        Ok(spec)
    }
}

impl Validate for LoadSpec {
    fn validate(&self) -> Result<(), FieldError> {
        match self {
            LoadSpec::Inertia { j, b } => {
                positive("j", *j, "inertia in kg·m²")?;
                non_negative("b", *b, "viscous friction in N·m·s/rad")
            }
            LoadSpec::Fan { j, b1, b2 } => {
                positive("j", *j, "inertia in kg·m²")?;
                non_negative("b1", *b1, "viscous friction in N·m·s/rad")?;
                non_negative("b2", *b2, "quadratic coefficient in N·m·s²/rad²")
            }
            LoadSpec::Friction {
                coulomb,
                stribeck,
                stribeck_speed,
                viscous,
                smooth_speed,
            } => {
                non_negative("coulomb", *coulomb, "Coulomb torque in N·m")?;
                non_negative("stribeck", *stribeck, "breakaway torque excess in N·m")?;
                positive("stribeck_speed", *stribeck_speed, "Stribeck speed in rad/s")?;
                non_negative("viscous", *viscous, "viscous friction in N·m·s/rad")?;
                positive(
                    "smooth_speed",
                    *smooth_speed,
                    "regularisation speed in rad/s",
                )
            }
            LoadSpec::Active(a) => match a {
                ActiveTorque::Constant { torque } => finite("torque", *torque, "torque in N·m"),
                ActiveTorque::Sine {
                    amplitude,
                    freq_hz,
                    phase_deg,
                    offset,
                } => {
                    finite("amplitude", *amplitude, "torque in N·m")?;
                    non_negative("freq_hz", *freq_hz, "frequency in Hz")?;
                    finite("phase_deg", *phase_deg, "phase in degrees")?;
                    finite("offset", *offset, "torque in N·m")
                }
                ActiveTorque::Engine {
                    mean,
                    amplitude,
                    cylinders,
                    strokes,
                    phase_deg,
                } => {
                    finite("mean", *mean, "torque in N·m")?;
                    finite("amplitude", *amplitude, "torque in N·m")?;
                    if *cylinders == 0 {
                        return Err(FieldError::new("cylinders", "must be at least 1, got 0"));
                    }
                    if *strokes != 2 && *strokes != 4 {
                        return Err(FieldError::new(
                            "strokes",
                            format!("must be 2 or 4, got {strokes}"),
                        ));
                    }
                    finite("phase_deg", *phase_deg, "phase in degrees")
                }
                ActiveTorque::Table { .. } => Ok(()),
            },
            LoadSpec::Wheel {
                radius,
                mass,
                cd_a,
                crr,
                rho,
                g,
                grade,
                j_wheel,
                smooth_speed,
            } => {
                positive("radius", *radius, "radius in m")?;
                positive("mass", *mass, "mass in kg")?;
                non_negative("cd_a", *cd_a, "drag area in m²")?;
                non_negative("crr", *crr, "rolling-resistance coefficient")?;
                non_negative("rho", *rho, "air density in kg/m³")?;
                non_negative("g", *g, "gravity in m/s²")?;
                finite("grade", *grade, "grade in rad")?;
                non_negative("j_wheel", *j_wheel, "inertia in kg·m²")?;
                positive("smooth_speed", *smooth_speed, "regularisation speed in m/s")
            }
            LoadSpec::Sum(v) => {
                if v.is_empty() {
                    return Err(FieldError::new(
                        "",
                        "must list at least one load in `Sum([...])`",
                    ));
                }
                for (k, l) in v.iter().enumerate() {
                    l.validate().map_err(|e| e.within(&format!("[{k}]")))?;
                }
                Ok(())
            }
        }
    }
}

/// Loads a file that holds one [`LoadSpec`] (validated).
pub fn load_spec_file(path: &Path) -> Result<LoadSpec, ParamError> {
    load_validated(path)
}

#[cfg(test)]
mod field_tests {
    use super::*;

    #[test]
    fn fields_are_named_and_set_by_the_specs_own_names() {
        let fan = LoadSpec::Fan {
            j: 3e-6,
            b1: 1e-6,
            b2: 2e-6,
        };
        let names: Vec<String> = fan.fields().into_iter().map(|(n, _)| n).collect();
        assert_eq!(names, vec!["b1", "b2", "j"]);
        let f = fan.with_field("j", 4.5e-6).unwrap();
        assert_eq!(f.inertia(), 4.5e-6);
        assert!(fan.with_field("j", -1.0).unwrap_err().contains("positive"));
        assert!(
            fan.with_field("k", 1.0)
                .unwrap_err()
                .contains("`b1`, `b2`, `j`")
        );
        let sum = LoadSpec::Sum(vec![fan.clone(), LoadSpec::Inertia { j: 1e-6, b: 0.0 }]);
        assert!(sum.fields().iter().any(|(n, v)| n == "1.j" && *v == 1e-6));
        assert!((sum.with_field("1.j", 2e-6).unwrap().inertia() - 5e-6).abs() < 1e-18);
    }
}
