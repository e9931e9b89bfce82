//! `hil ui`: a live web dashboard of a running instance (the `hil-ui` crate; docs/ui.md).

use std::net::SocketAddr;
use std::process::ExitCode;

/// `hil ui`.
#[derive(clap::Args)]
pub struct UiArgs {
    /// Instance name.
    #[arg(long, default_value = "hil")]
    instance: String,
    /// Address and port to listen on (port 0: a free one, printed).
    #[arg(long, default_value = "127.0.0.1:0")]
    listen: SocketAddr,
    /// Plots and status only: no controls, every POST refused.
    #[arg(long)]
    read_only: bool,
}

/// Runs `hil ui` until SIGINT or SIGTERM.
pub fn ui(a: &UiArgs) -> ExitCode {
    if !hil_runtime::bus::valid_instance(&a.instance) {
        eprintln!(
            "error: --instance {:?} is invalid: use 1 to 32 of A-Z a-z 0-9 _ -",
            a.instance
        );
        return ExitCode::from(2);
    }
    let root = std::env::current_dir().unwrap_or_default();
    match hil_ui::serve(hil_ui::Options {
        instance: a.instance.clone(),
        listen: a.listen,
        read_only: a.read_only,
        registry: crate::kinds,
        root,
    }) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// `hil run --ui`: starts `hil ui` for `instance` beside the run, in a process of its own
/// (the HTTP stack never runs in the supervisor or a node), on a free loopback port; it
/// prints its URL. `None` (with a warning) when it cannot start: the run goes on.
pub fn spawn(instance: &str) -> Option<std::process::Child> {
    let exe = std::env::current_exe().ok()?;
    std::process::Command::new(exe)
        .args(["ui", "--instance", instance, "--listen", "127.0.0.1:0"])
        .stdin(std::process::Stdio::null())
        .spawn()
        .map_err(|e| eprintln!("warning: --ui: cannot start `hil ui`: {e}"))
        .ok()
}

/// Stops the `hil ui` of [`spawn`] when the run has ended (SIGTERM; it lets go of the bus).
pub fn end(child: Option<std::process::Child>) {
    if let Some(mut c) = child {
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        let _ = c.wait();
    }
}
