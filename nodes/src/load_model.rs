//! The `LoadModel` kind: turns the rig's sensor frame into the load-motor current that
//! emulates a load, with a law of `hil_models::emulation`.
//!
//! ```ron
//! "emulator": LoadModel(rig: "../params/rig_emulated_load.ron", load: "../loads/fan.ron",
//!                       law: ModelFollowing(estimator: Observer(bandwidth_hz: 40.0))),
//! ```
//!
//! `hil check` runs the stability guard of the law on the linearised rig and rejects
//! settings that diverge.

use anyhow::{Result, anyhow};
use hil_config::ParamError;
use hil_models::emulation::{EmulationInput, Emulator, EmulatorRig, LawSpec, stability};
use hil_models::load::{LoadSpec, load_spec_file};
use hil_models::rig::RigParams;
use hil_runtime::kind::{BuiltIn, CheckContext, Declared, Role, SwapWith, Tunable};
use hil_runtime::node::{Input, Io, Node, Output, Setup};
use hil_runtime::signals::Ports;
use serde::{Deserialize, Serialize};
use std::path::Path;

hil_runtime::signals! {
    /// Input `sensors`: what the law needs of the rig's sensor frame.
    pub struct Sensors {
        /// Actuator encoder count.
        count1: "",
        /// Load-motor encoder count.
        count2: "",
        /// Measured actuator current, A.
        i1: "A",
        /// Time of the last load-motor encoder edge, s.
        edge_time2: "s",
    }
}

hil_runtime::signals! {
    /// Output `cmd`: the load-motor current and the estimates it used.
    pub struct Command {
        /// Load-motor current command, A.
        i: "A",
        /// Speed estimate of the load motor, rad/s.
        omega_hat: "rad/s",
        /// Acceleration estimate, rad/s².
        alpha_hat: "rad/s²",
        /// Torque of the virtual load J_L·α + T_L, N·m.
        torque_ref: "N·m",
        /// Reference-model speed (model following), rad/s.
        omega_ref: "rad/s",
        /// Feed-forward part of i, A.
        i_ff: "A",
        /// Feedback (PI) part of i, A.
        i_fb: "A",
    }
}

/// A `LoadModel` node as written in a graph file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(rename = "LoadModel", deny_unknown_fields)]
pub struct LoadModelConfig {
    /// Rig parameter file that describes the emulator motor and the actuator.
    pub rig: String,
    /// Load to emulate (a `LoadSpec` file), relative to the graph file.
    pub load: String,
    /// Emulation law.
    #[serde(default)]
    pub law: LawSpec,
    /// The load itself, as `load` held it when the supervisor checked the node (its table
    /// paths absolute): a restart runs this instead of re-reading `load`, which may have
    /// changed on disk since. Not written in graph files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spec: Option<LoadSpec>,
}

impl LoadModelConfig {
    /// The load spec to run: the one taken in, or the file `load` (resolved with `path`),
    /// its table paths made absolute.
    fn load_spec(&self, path: impl Fn(&str) -> std::path::PathBuf) -> Result<LoadSpec, ParamError> {
        if let Some(s) = &self.spec {
            return Ok(s.clone());
        }
        let load_path = path(&self.load);
        let mut spec = load_spec_file(&load_path)?;
        spec.rebase(load_path.parent().unwrap_or(Path::new(".")));
        Ok(spec)
    }
}

/// The `LoadModel` kind.
pub struct LoadModelKind;

impl BuiltIn for LoadModelKind {
    const NAME: &'static str = "LoadModel";
    type Config = LoadModelConfig;
    type Node = LoadModel;

    fn declare(_: &LoadModelConfig) -> Declared {
        Declared::new(
            Role::Compute,
            Ports::new()
                .input::<Sensors>("sensors")
                .output::<Command>("cmd"),
        )
    }

    fn check(c: &LoadModelConfig, ctx: &mut CheckContext) -> Result<(), ParamError> {
        let name = ctx.name;
        let rig_path = ctx.file(&c.rig, "rig parameter file")?;
        let rp = RigParams::load(&rig_path)?;
        let Some(er) = EmulatorRig::from_rig(&rp, ctx.period) else {
            return Err(ctx.at_literal(&c.rig, format!(
                "rig file {:?} of load model `{name}` has no `load_motor`; a load model needs the emulator motor's parameters", c.rig)));
        };
        if c.spec.is_none() {
            ctx.file(&c.load, "load file")?;
        }
        let spec = c.load_spec(|p| ctx.path(p))?;
        guard(&c.law, &spec, &er, ctx)
            .map_err(|(msg, at_law)| {
                if at_law {
                    ctx.at_key("law", msg)
                } else {
                    ctx.error(msg)
                }
            })?
            .into_iter()
            .for_each(|w| ctx.warn(w));
        Ok(())
    }

    fn tunables(c: &LoadModelConfig, dir: &Path) -> Vec<Tunable> {
        let Ok(spec) = c.load_spec(|p| hil_config::resolve(dir, Path::new(p))) else {
            return Vec::new();
        };
        spec.fields()
            .into_iter()
            .map(|(name, value)| Tunable::new(&name, value, 0.0, f64::MAX, unit_of(&name)))
            .collect()
    }

    fn check_set(
        c: &LoadModelConfig,
        ctx: &mut CheckContext,
        name: &str,
        value: f64,
    ) -> Result<(), String> {
        let spec = c.load_spec(|p| ctx.path(p)).map_err(|e| e.to_string())?;
        let spec = spec.with_field(name, value)?;
        let rp = RigParams::load(&ctx.path(&c.rig)).map_err(|e| e.to_string())?;
        let er = EmulatorRig::from_rig(&rp, ctx.period).ok_or("the rig file has no load motor")?;
        guard(&c.law, &spec, &er, ctx)
            .map(|_| ())
            .map_err(|(m, _)| m)
    }

    fn freeze(c: &LoadModelConfig, dir: &Path) -> Option<Result<LoadModelConfig, String>> {
        Some(
            c.load_spec(|p| hil_config::resolve(dir, Path::new(p)))
                .map(|spec| LoadModelConfig {
                    spec: Some(spec),
                    ..c.clone()
                })
                .map_err(|e| e.to_string()),
        )
    }

    fn swap(mut c: LoadModelConfig, with: &SwapWith) -> Result<LoadModelConfig, String> {
        if with.exec.is_some() {
            return Err(
                "a load model is swapped with --spec LOAD_FILE (and --law), not --exec".into(),
            );
        }
        if with.spec.is_none() && with.law.is_none() {
            return Err("give the new load with --spec LOAD_FILE (and/or a new --law)".into());
        }
        if let Some(spec) = &with.spec {
            c.load = spec.display().to_string();
            c.spec = None;
        }
        if let Some(law) = &with.law {
            c.law = hil_config::ron_options()
                .from_str(law)
                .map_err(|e| format!("--law {law:?} is not a law: {e}; e.g. `ModelFollowing(estimator: Observer(bandwidth_hz: 40.0))`"))?;
        }
        Ok(c)
    }

    fn build(c: LoadModelConfig, setup: &Setup) -> Result<LoadModel> {
        let rig_path = setup.path(&c.rig);
        let rig = RigParams::load(&rig_path)?;
        let er = EmulatorRig::from_rig(&rig, setup.period()).ok_or_else(|| {
            anyhow!(
                "rig file {} has no load_motor (with its amplifier)",
                rig_path.display()
            )
        })?;
        let load_path = setup.path(&c.load);
        let spec = c.load_spec(|p| setup.path(p))?;
        let dir = load_path.parent().unwrap_or(Path::new("."));
        let load = spec.build(dir)?;
        Ok(LoadModel {
            emulator: Emulator::new(&c.law, load, er),
            spec,
            dir: dir.to_path_buf(),
            sensors: setup.input("sensors")?,
            cmd: setup.output("cmd")?,
        })
    }
}

/// The unit of a load spec's field, by the field's name.
fn unit_of(field: &str) -> &'static str {
    let f = field.rsplit('.').next().unwrap_or(field);
    match f {
        "j" | "j_wheel" => "kg·m²",
        "b" | "b1" | "viscous" => "N·m·s/rad",
        "b2" => "N·m·s²/rad²",
        "coulomb" | "stribeck" => "N·m",
        "stribeck_speed" | "smooth_speed" => "rad/s",
        "radius" => "m",
        "mass" => "kg",
        "cd_a" => "m²",
        _ => "",
    }
}

/// The stability guard: the law and its estimator must give a stable loop on this rig with
/// this load. `Ok` holds warnings; an error says why, and whether it is about the law.
fn guard(
    law: &LawSpec,
    spec: &hil_models::load::LoadSpec,
    er: &EmulatorRig,
    ctx: &CheckContext,
) -> Result<Vec<String>, (String, bool)> {
    let name = ctx.name;
    law.validate(ctx.period)
        .map_err(|e| (format!("law of load model `{name}`: {e}"), true))?;
    let s =
        stability(law, spec, er).map_err(|e| (format!("law of load model `{name}`: {e}"), true))?;
    let raw_id =
        law.estimator().is_raw_difference() && matches!(law, LawSpec::InverseDynamics { .. });
    if !s.stable {
        let why = if raw_id {
            format!(
                "inverse dynamics with raw differencing is stable only for −1 < k < 2 (rule of thumb |k| < 1), k = (J_L − J₂)/(J₁ + J₂); here k = {:.3}",
                s.k
            )
        } else {
            format!(
                "the closed loop of this law and estimator on the linearised rig diverges (k = (J_L − J₂)/(J₁ + J₂) = {:.3})",
                s.k
            )
        };
        return Err((
            format!(
                "law of load model `{name}` is unstable: {why}; use ModelFollowing, a filtered estimator (e.g. `Observer(bandwidth_hz: 40.0)`), or a load closer to the load motor's own inertia"
            ),
            true,
        ));
    }
    let mut warnings = Vec::new();
    if raw_id && s.k.abs() >= 1.0 {
        warnings.push(format!(
            "inverse dynamics with raw differencing at k = (J_L − J₂)/(J₁ + J₂) = {:.3}: outside the |k| < 1 rule; with this timing the loop is stable only for −1 < k < 2, so the margin is small",
            s.k
        ));
    }
    Ok(warnings)
}

/// Publishes `cmd` (current `i`, A, and the estimates it used).
pub struct LoadModel {
    emulator: Emulator,
    /// The load as it stands (`hil set` changes its fields).
    spec: hil_models::load::LoadSpec,
    /// Folder the load's relative paths resolve against.
    dir: std::path::PathBuf,
    sensors: Input<Sensors>,
    cmd: Output<Command>,
}

impl Node for LoadModel {
    fn set_param(&mut self, name: &str, value: f64) -> Result<()> {
        let spec = self
            .spec
            .with_field(name, value)
            .map_err(|e| anyhow!("{e}"))?;
        let load = spec.build(&self.dir)?;
        self.emulator.set_load(load);
        self.spec = spec;
        Ok(())
    }

    fn cycle(&mut self, io: &mut Io) -> Result<()> {
        let s = io.read(self.sensors);
        let out = self.emulator.step(&EmulationInput {
            t: io.t(),
            count1: s.count1 as i64,
            count2: s.count2 as i64,
            i1: s.i1,
            edge_time2: s.edge_time2,
        });
        io.write(
            self.cmd,
            &Command {
                i: out.i,
                omega_hat: out.estimate.omega,
                alpha_hat: out.estimate.alpha,
                torque_ref: out.torque_ref,
                omega_ref: out.omega_ref,
                i_ff: out.i_ff,
                i_fb: out.i_fb,
            },
        );
        Ok(())
    }
}
