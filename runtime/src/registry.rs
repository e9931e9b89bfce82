//! The registry as the runtime fills it: [`Registry::new`] with the runtime's own kinds
//! (`Exec`, `Recorder`), and [`Registry::with`], the adapter that makes a [`BuiltIn`] kind a
//! [`Kind`] whose process runs its node in the node loop. It sits above both the plug-in API
//! ([`crate::kind`]) and the node loop ([`crate::node_loop`]), so that the plug-in API
//! never imports the loop.

use crate::exec::ExecKind;
use crate::kind::{BuiltIn, CheckContext, Declared, Kind, Registry, SwapWith, config_of};
use crate::node::{Node, NodeEnv, Setup};
use crate::node_loop::run_with;
use crate::recorder::RecorderKind;
use hil_config::ParamError;
use std::marker::PhantomData;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

impl Default for Registry {
    fn default() -> Self {
        Registry::new()
    }
}

impl Registry {
    /// The generic kinds: `Exec` and `Recorder`.
    pub fn new() -> Registry {
        Registry::empty()
            .with_kind(ExecKind)
            .with_kind(RecorderKind)
    }

    /// Registers a [`BuiltIn`] kind.
    pub fn with<K: BuiltIn>(self) -> Registry {
        self.with_kind(Typed::<K>(PhantomData))
    }
}

/// A [`BuiltIn`] kind as the registry holds it.
struct Typed<K>(PhantomData<fn() -> K>);

impl<K: BuiltIn> Kind for Typed<K> {
    fn name(&self) -> &'static str {
        K::NAME
    }

    fn check(&self, ctx: &mut CheckContext) -> Result<Declared, ParamError> {
        let config: K::Config = ctx.entry.parse()?;
        K::check(&config, ctx)?;
        let mut d = K::declare(&config);
        d.tunables = K::tunables(&config, ctx.dir);
        Ok(d)
    }

    fn check_set(&self, ctx: &mut CheckContext, name: &str, value: f64) -> Result<(), String> {
        let config: K::Config = ctx.entry.parse().map_err(|e| e.to_string())?;
        K::check_set(&config, ctx, name, value)
    }

    fn run(&self, env: &NodeEnv, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
        // Parsed where the node is made: a process in shadow may make it again.
        run_with(env, stop, |setup| K::build(config_of(setup.node)?, setup))
    }

    fn build_node(&self, setup: &Setup) -> Option<anyhow::Result<Box<dyn Node>>> {
        Some(
            config_of::<K::Config>(setup.node)
                .and_then(|c| K::build(c, setup))
                .map(|n| Box::new(n) as Box<dyn Node>),
        )
    }

    fn freeze(&self, entry: &str, dir: &Path) -> Result<String, String> {
        let config: K::Config = hil_config::ron_options()
            .from_str(entry)
            .map_err(|e| format!("the node's entry is unreadable: {e}"))?;
        match K::freeze(&config, dir) {
            None => Ok(entry.to_string()),
            Some(frozen) => ron::ser::to_string_pretty(
                &frozen?,
                ron::ser::PrettyConfig::new().struct_names(true),
            )
            .map_err(|e| format!("cannot write the entry: {e}")),
        }
    }

    fn swap(&self, entry: &str, with: &SwapWith) -> Result<String, String> {
        let config: K::Config = hil_config::ron_options()
            .from_str(entry)
            .map_err(|e| format!("the node's entry is unreadable: {e}"))?;
        let new = K::swap(config, with)?;
        ron::ser::to_string_pretty(&new, ron::ser::PrettyConfig::new().struct_names(true))
            .map_err(|e| format!("cannot write the new entry: {e}"))
    }
}
