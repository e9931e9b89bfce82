//! How the supervisor starts the process of a node's generation: `hil node` for a built-in
//! kind, the user's program for `Exec`, with the instance, the graph and the generation in
//! the environment, and (restarts, swaps) the node's entry in a file of its own.

use crate::graph::NodeInfo;
use crate::kind::Launch;
use crate::process::{ChildProc, env};
use anyhow::{Result, anyhow};
use std::path::PathBuf;
use std::process::Command;

/// How the supervisor starts node processes.
pub(crate) struct Spawner {
    /// The program that runs built-in kinds (`hil node`).
    pub hil: PathBuf,
    /// Instance name.
    pub instance: String,
    /// The resolved graph the children read.
    pub graph_file: PathBuf,
    /// The instance's folder.
    pub dir: PathBuf,
    /// Trace override for recorders.
    pub trace: Option<PathBuf>,
}

impl Spawner {
    /// Starts generation `generation` of `info`; `first_cycle` tells it where to begin,
    /// `own_entry` hands it `info` instead of the graph's entry (a restart, a swap),
    /// `shadow` makes it a swap's new process ([`env::SHADOW`]).
    pub fn spawn(
        &self,
        info: &NodeInfo,
        generation: u32,
        first_cycle: Option<u64>,
        own_entry: bool,
        shadow: bool,
    ) -> Result<ChildProc> {
        let mut cmd = match &info.launch {
            Launch::Program { path, args } => {
                let mut c = Command::new(path);
                c.args(args);
                c
            }
            Launch::BuiltIn => {
                let mut c = Command::new(&self.hil);
                c.args(["node", "--instance", &self.instance, &info.name]);
                c
            }
        };
        cmd.env(env::INSTANCE, &self.instance)
            .env(env::GRAPH, &self.graph_file)
            .env(env::NODE, &info.name)
            .env(env::GENERATION, generation.to_string())
            .env(env::SUPERVISOR_PID, std::process::id().to_string())
            .stdin(std::process::Stdio::null());
        if let Some(c) = first_cycle {
            cmd.env(env::FIRST_CYCLE, c.to_string());
        }
        if shadow {
            cmd.env(env::SHADOW, "1");
        }
        if own_entry {
            let p = self.entry_file(&info.name, generation);
            let text = ron::ser::to_string(info).map_err(|e| anyhow!("{e}"))?;
            std::fs::write(&p, text)?;
            cmd.env(env::NODE_INFO, &p);
        }
        if let Some(t) = &self.trace {
            cmd.env(env::TRACE, std::path::absolute(t)?);
        }
        ChildProc::spawn(&self.instance, &info.name, generation, cmd)
            .map_err(|e| anyhow!("cannot start node `{}`: {e}", info.name))
    }

    /// The entry file of generation `generation` of node `name`.
    pub(super) fn entry_file(&self, name: &str, generation: u32) -> PathBuf {
        self.dir.join(format!("node.{name}.{generation}.ron"))
    }
}
