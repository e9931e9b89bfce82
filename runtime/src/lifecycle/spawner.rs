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
        let mut cmd = self.command(info, generation);
        if let Some(c) = first_cycle {
            cmd.env(env::FIRST_CYCLE, c.to_string());
        }
        if shadow {
            cmd.env(env::SHADOW, "1");
        }
        if own_entry {
            cmd.env(env::NODE_INFO, self.write_entry(info, generation)?);
        }
        self.start(info, generation, cmd)
    }

    /// Starts a standby process of `info` (a built-in kind): it opens the node's ports and
    /// waits for an order ([`env::STANDBY`]); it counts as generation 0 until one comes.
    pub fn spawn_standby(&self, info: &NodeInfo) -> Result<ChildProc> {
        let mut cmd = self.command(info, 0);
        cmd.env(env::STANDBY, "1");
        let mut c = self.start(info, 0, cmd)?;
        // Its end is not a failure of the node.
        c.settled = true;
        Ok(c)
    }

    /// Writes `info` as the entry of generation `generation` (a restart's, a swap's);
    /// returns its path.
    pub fn write_entry(&self, info: &NodeInfo, generation: u32) -> Result<PathBuf> {
        let p = self.entry_file(&info.name, generation);
        let text = ron::ser::to_string(info).map_err(|e| anyhow!("{e}"))?;
        std::fs::write(&p, text)?;
        Ok(p)
    }

    /// The command of generation `generation` of `info`, with the run's environment.
    fn command(&self, info: &NodeInfo, generation: u32) -> Command {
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
        if let Some(t) = &self.trace {
            cmd.env(
                env::TRACE,
                std::path::absolute(t).unwrap_or_else(|_| t.clone()),
            );
        }
        cmd
    }

    fn start(&self, info: &NodeInfo, generation: u32, cmd: Command) -> Result<ChildProc> {
        // `hil node` asks for its parent-death signal itself (and checks its parent), so
        // that the standard library starts it with posix_spawn: no fork of the
        // supervisor's address space on the loop's thread. A user's program may not.
        let own_death_signal = matches!(info.launch, Launch::BuiltIn);
        ChildProc::spawn(
            &self.instance,
            &info.name,
            generation,
            cmd,
            !own_death_signal,
        )
        .map_err(|e| anyhow!("cannot start node `{}`: {e}", info.name))
    }

    /// The entry file of generation `generation` of node `name`.
    pub(super) fn entry_file(&self, name: &str, generation: u32) -> PathBuf {
        self.dir.join(format!("node.{name}.{generation}.ron"))
    }
}
