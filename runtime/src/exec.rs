//! The `Exec` kind: a user's program written against [`crate::node`], with the ports and
//! numeric parameters the graph gives it.
//!
//! ```ron
//! "gain": Exec(program: "gain_node", params: {"k": 2.0},
//!              inputs: {"in": ["omega1"]}, outputs: {"out": ["y"]}),
//! ```

use crate::kind::{CheckContext, Declared, Kind, Launch, Role, SwapWith, Tunable};
use crate::node::NodeEnv;
use crate::signals::Ports;
use hil_config::ParamError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// An `Exec` node as written in a graph file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(rename = "Exec", deny_unknown_fields)]
pub struct ExecConfig {
    /// Program: a path relative to the graph file, or a name looked up in the graph's
    /// folder, next to `hil`, in its `examples/` folder, then on PATH.
    pub program: String,
    /// Command-line arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// Numeric parameters the node reads with `Setup::param`.
    #[serde(default)]
    pub params: BTreeMap<String, f64>,
    /// Input ports and their signal names.
    #[serde(default)]
    pub inputs: BTreeMap<String, Vec<String>>,
    /// Output ports and their signal names.
    #[serde(default)]
    pub outputs: BTreeMap<String, Vec<String>>,
    /// True for a driver: outputs are sampled at the cycle start, inputs are due by the
    /// deadline.
    #[serde(default)]
    pub driver: bool,
    /// The `params` that `hil set` may change while the node runs, with their valid
    /// ranges; the program takes a change in `Node::set_param`.
    #[serde(default)]
    pub tunable: BTreeMap<String, Range>,
}

/// A closed range of valid values.
#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    /// Smallest valid value.
    pub min: f64,
    /// Largest valid value.
    pub max: f64,
}

/// Where the program of an `Exec` node was looked for, and what was found.
#[derive(Debug, Clone, PartialEq)]
pub enum Found {
    /// An executable file.
    Program(PathBuf),
    /// A file that is not executable.
    NotExecutable(PathBuf),
    /// Nothing.
    Missing,
}

fn is_executable(p: &Path) -> bool {
    std::fs::metadata(p).is_ok_and(|m| m.permissions().mode() & 0o111 != 0)
}

/// Finds the executable of an `Exec` node: a path (with `/`) relative to the graph folder;
/// else a name in the graph folder, next to the running binary, in its `examples/` folder,
/// then on PATH.
pub fn find_program(program: &str, graph_dir: &Path) -> Found {
    let candidates: Vec<PathBuf> = if program.contains('/') {
        vec![hil_config::resolve(graph_dir, Path::new(program))]
    } else {
        let mut dirs = vec![graph_dir.to_path_buf()];
        if let Ok(exe) = std::env::current_exe()
            && let Some(d) = exe.parent()
        {
            dirs.push(d.to_path_buf());
            dirs.push(d.join("examples"));
            // Test binaries live in target/<profile>/deps.
            if let Some(up) = d.parent() {
                dirs.push(up.join("examples"));
            }
        }
        if let Some(path) = std::env::var_os("PATH") {
            dirs.extend(std::env::split_paths(&path));
        }
        dirs.into_iter().map(|d| d.join(program)).collect()
    };
    let files: Vec<&PathBuf> = candidates.iter().filter(|p| p.is_file()).collect();
    if let Some(p) = files.iter().find(|p| is_executable(p)) {
        return Found::Program(std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf()));
    }
    match files.first() {
        Some(p) => Found::NotExecutable(p.to_path_buf()),
        None => Found::Missing,
    }
}

/// The `Exec` kind.
pub struct ExecKind;

impl Kind for ExecKind {
    fn name(&self) -> &'static str {
        "Exec"
    }

    fn check(&self, ctx: &mut CheckContext) -> Result<Declared, ParamError> {
        let c: ExecConfig = ctx.entry.parse()?;
        let path = match find_program(&c.program, ctx.dir) {
            Found::Program(p) => p,
            Found::NotExecutable(p) => {
                return Err(ctx.at_literal(
                    &c.program,
                    format!(
                        "program {:?} of node `{}` ({}) is not executable; make it so with `chmod +x`",
                        c.program,
                        ctx.name,
                        p.display()
                    ),
                ));
            }
            Found::Missing => {
                let hint = if c.program.contains('/') {
                    String::new()
                } else {
                    "; hil's own examples are built by `cargo build --release --examples`".into()
                };
                return Err(ctx.at_literal(
                    &c.program,
                    format!(
                        "program {:?} of node `{}` was not found in the graph's folder, next to `hil`, in its examples/ folder or on PATH{hint}",
                        c.program, ctx.name
                    ),
                ));
            }
        };
        let mut tunables = Vec::new();
        for (name, r) in &c.tunable {
            let Some(&value) = c.params.get(name) else {
                return Err(ctx.at_literal(
                    name,
                    format!("tunable `{name}` of node `{}` is not one of its `params`; give it a value there", ctx.name),
                ));
            };
            if !(r.min.is_finite() && r.max.is_finite() && r.min <= value && value <= r.max) {
                return Err(ctx.at_literal(
                    name,
                    format!("tunable `{name}` of node `{}` needs finite min ≤ max around its value {value}, got {} to {}", ctx.name, r.min, r.max),
                ));
            }
            tunables.push(Tunable::new(name, value, r.min, r.max, ""));
        }
        let mut ports = Ports::new();
        for (name, signals) in &c.inputs {
            ports = ports.input_named(name, signals.clone());
        }
        for (name, signals) in &c.outputs {
            ports = ports.output_named(name, signals.clone(), c.driver);
        }
        Ok(Declared {
            role: if c.driver {
                Role::Driver
            } else {
                Role::Compute
            },
            ports,
            params: c.params,
            launch: Launch::Program { path, args: c.args },
            tunables,
        })
    }

    fn swap(&self, entry: &str, with: &SwapWith) -> Result<String, String> {
        let mut c: ExecConfig = hil_config::ron_options()
            .from_str(entry)
            .map_err(|e| format!("the node's entry is unreadable: {e}"))?;
        let Some(cmd) = &with.exec else {
            return Err("an Exec node is swapped with --exec PROGRAM [ARGS...]".into());
        };
        let (program, args) = cmd.split_first().ok_or("--exec needs a program")?;
        c.program = program.clone();
        c.args = args.to_vec();
        ron::ser::to_string_pretty(&c, ron::ser::PrettyConfig::new().struct_names(true))
            .map_err(|e| format!("cannot write the new entry: {e}"))
    }

    fn run(&self, env: &NodeEnv, _stop: Arc<AtomicBool>) -> anyhow::Result<()> {
        anyhow::bail!(
            "node `{}` is an Exec node: it runs its own program",
            env.name
        )
    }
}
