//! The subcommands that talk to a running instance: `hil status`, `hil stop`, `hil list`,
//! `hil swap`, `hil set`, `hil get`. Each is a thin wrapper over `hil_runtime::control` and
//! `hil_runtime::swap`; the checks of `set` and `swap` are the runtime's, which the
//! supervisor runs again on every request it gets.

use hil_runtime::control::{self, Request, Status};
use hil_runtime::kind::{Registry, SwapWith};
use hil_runtime::swap::{Refused, prepare, running_now};
use std::path::PathBuf;
use std::process::ExitCode;

/// `hil status`.
#[derive(clap::Args)]
pub struct StatusArgs {
    /// Instance name.
    #[arg(long, default_value = "hil")]
    instance: String,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// `hil stop`.
#[derive(clap::Args)]
pub struct StopArgs {
    /// Instance name.
    #[arg(long, default_value = "hil")]
    instance: String,
}

/// `hil swap`.
#[derive(clap::Args)]
pub struct SwapArgs {
    /// The node to swap (a load model or an Exec node).
    node: String,
    /// The new spec: for a load model, a load file.
    #[arg(long, conflicts_with = "exec")]
    spec: Option<PathBuf>,
    /// A new emulation law (RON), for a load model, e.g. `ModelFollowing()`.
    #[arg(long)]
    law: Option<String>,
    /// The new program and its arguments, for an Exec node.
    #[arg(long, num_args = 1.., allow_hyphen_values = true)]
    exec: Option<Vec<String>>,
    /// Instance name.
    #[arg(long, default_value = "hil")]
    instance: String,
    /// Cycles the new process must meet its deadlines in shadow before it takes over.
    #[arg(long, default_value_t = 50)]
    warmup: u64,
    /// Cycles over which consumers ramp from the old output to the new (0: at once).
    #[arg(long, default_value_t = 0)]
    blend: u32,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

/// `hil set`.
#[derive(clap::Args)]
pub struct SetArgs {
    /// `NODE.PARAM`, e.g. `emulator.j`.
    target: String,
    /// The new value (SI).
    #[arg(allow_hyphen_values = true)]
    value: f64,
    /// Instance name.
    #[arg(long, default_value = "hil")]
    instance: String,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

/// `hil get`.
#[derive(clap::Args)]
pub struct GetArgs {
    /// `NODE` or `NODE.PARAM`; none: every node's parameters.
    target: Option<String>,
    /// Instance name.
    #[arg(long, default_value = "hil")]
    instance: String,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn fail(code: u8, msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(code)
}

fn status_of(instance: &str) -> Result<Status, String> {
    let r = control::request(instance, &Request::Status).map_err(|e| format!("{e:#}"))?;
    r.status
        .ok_or_else(|| r.error.unwrap_or_else(|| "no status in the reply".into()))
}

/// The graph of a running instance as it runs now (after its swaps and changes), and its
/// status.
fn now(instance: &str) -> Result<(hil_runtime::graph::Graph, Status), String> {
    if !hil_runtime::instance::is_running(instance) {
        return Err(format!(
            "no instance `{instance}` is running (see `hil list`)"
        ));
    }
    let status = status_of(instance)?;
    let graph = running_now(instance, &status).map_err(|e| match e {
        Refused::Input(m) | Refused::Run(m) => m,
    })?;
    Ok((graph, status))
}

/// `hil status`: the nodes of a running instance.
pub fn status(a: &StatusArgs) -> ExitCode {
    let s = match status_of(&a.instance) {
        Ok(s) => s,
        Err(e) => return fail(1, e),
    };
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&s).expect("status serialises")
        );
        return ExitCode::SUCCESS;
    }
    println!(
        "instance {} (pid {}): {} at {} Hz, cycle {}, up {:.1} s, {} missed and {} fallback cycles\n  graph {}",
        s.instance,
        s.pid,
        s.mode,
        s.rate_hz,
        s.cycle,
        s.uptime_s,
        s.missed_cycles,
        s.fallback_cycles,
        s.graph
    );
    let l = &s.latency;
    if l.samples > 0 {
        println!(
            "  tick-to-actuate latency so far: p50 ≤ {:.0} µs, p99 ≤ {:.0} µs, max {:.1} µs ({} cycles)",
            l.quantile_us(0.5),
            l.quantile_us(0.99),
            l.max_us,
            l.samples
        );
    }
    println!(
        "{:<14} {:<10} {:>7} {:>4} {:<9} {:>8} {:>7} {:>10} {:>8}",
        "NODE", "KIND", "PID", "GEN", "STATE", "RESTARTS", "MISSES", "WORST µs", "UP s"
    );
    for n in &s.nodes {
        println!(
            "{:<14} {:<10} {:>7} {:>4} {:<9} {:>8} {:>7} {:>10.1} {:>8.1}",
            n.name,
            n.kind,
            n.pid,
            n.generation,
            n.state,
            n.restarts,
            n.misses,
            n.worst_latency_us,
            n.uptime_s
        );
        if let Some(c) = &n.cause {
            println!("  {}: {c}", n.name);
        }
    }
    ExitCode::SUCCESS
}

/// `hil stop`: ends a run as planned (exit 0, trace complete).
pub fn stop(a: &StopArgs) -> ExitCode {
    match control::request(&a.instance, &Request::Stop) {
        Ok(r) if r.ok => {
            // Wait until the supervisor has let go of the instance.
            let until = std::time::Instant::now() + std::time::Duration::from_secs(15);
            while hil_runtime::instance::is_running(&a.instance) {
                if std::time::Instant::now() > until {
                    return fail(
                        1,
                        format!("instance `{}` did not stop within 15 s", a.instance),
                    );
                }
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            println!("stopped instance `{}`", a.instance);
            ExitCode::SUCCESS
        }
        Ok(r) => fail(1, r.error.unwrap_or_default()),
        Err(e) => fail(1, format!("{e:#}")),
    }
}

/// `hil list`: this user's running instances.
pub fn list() -> ExitCode {
    let names = hil_runtime::instance::running();
    if names.is_empty() {
        println!("no instance is running");
        return ExitCode::SUCCESS;
    }
    for name in names {
        match status_of(&name) {
            Ok(s) => println!(
                "{name:<24} pid {:<7} {} {} Hz, cycle {}, graph {}",
                s.pid, s.mode, s.rate_hz, s.cycle, s.graph
            ),
            Err(_) => println!("{name:<24} (starting)"),
        }
    }
    ExitCode::SUCCESS
}

/// `hil swap`: replaces a node's process on a running rig.
pub fn swap(a: &SwapArgs, registry: &Registry) -> ExitCode {
    let graph = match now(&a.instance) {
        Ok(g) => g.0,
        Err(e) => return fail(1, e),
    };
    let with = SwapWith {
        spec: a.spec.clone(),
        law: a.law.clone(),
        exec: a.exec.clone(),
    };
    let req = match prepare(registry, &graph, &a.node, with, a.warmup, a.blend) {
        Ok(r) => r,
        Err(Refused::Input(m)) => return fail(2, m),
        Err(Refused::Run(m)) => return fail(1, m),
    };
    match control::request(&a.instance, &Request::Swap(req)) {
        Ok(r) => match (r.ok, r.swap) {
            (true, Some(d)) => {
                if a.json {
                    println!(
                        "{}",
                        serde_json::json!({
                            "node": d.node,
                            "generation": d.generation,
                            "warmup_start": d.warmup_start,
                            "cycle": d.cycle,
                            "seconds": d.seconds,
                        })
                    );
                } else {
                    println!(
                        "swapped `{}`: generation {} active from cycle {} (warm-up from cycle {}, {:.3} s)",
                        d.node, d.generation, d.cycle, d.warmup_start, d.seconds
                    );
                }
                ExitCode::SUCCESS
            }
            _ => fail(1, r.error.unwrap_or_else(|| "the swap failed".into())),
        },
        Err(e) => fail(1, format!("{e:#}")),
    }
}

/// `hil set NODE.PARAM VALUE`: changes a tunable parameter of a running node at an
/// announced cycle; an unknown name or an invalid value changes nothing (exit 2).
pub fn set(a: &SetArgs, registry: &Registry) -> ExitCode {
    let Some((node, param)) = a.target.split_once('.') else {
        return fail(
            2,
            format!(
                "{:?} must name a parameter as NODE.PARAM, e.g. emulator.j",
                a.target
            ),
        );
    };
    let graph = match now(&a.instance) {
        Ok(g) => g.0,
        Err(e) => return fail(1, e),
    };
    // The same check the supervisor runs again on the request.
    let index = match hil_runtime::swap::check_set(registry, &graph, node, param, a.value) {
        Ok(i) => i,
        Err(e) => return fail(2, e),
    };
    let req = control::SetRequest {
        node: node.to_string(),
        param: index,
        value: a.value,
    };
    match control::request(&a.instance, &Request::Set(req)) {
        Ok(r) => match (r.ok, r.set) {
            (true, Some(d)) => {
                if a.json {
                    println!("{}", serde_json::to_string(&d).expect("serialises"));
                } else {
                    println!(
                        "{}.{} = {} from cycle {}",
                        d.node, d.param, d.value, d.cycle
                    );
                }
                ExitCode::SUCCESS
            }
            _ => fail(1, r.error.unwrap_or_else(|| "the change failed".into())),
        },
        Err(e) => fail(1, format!("{e:#}")),
    }
}

/// `hil get [NODE[.PARAM]]`: the tunable parameters of a running instance.
pub fn get(a: &GetArgs) -> ExitCode {
    let s = match status_of(&a.instance) {
        Ok(s) => s,
        Err(e) => return fail(1, e),
    };
    let (node, param) = match &a.target {
        None => (None, None),
        Some(t) => match t.split_once('.') {
            Some((n, p)) => (Some(n), Some(p)),
            None => (Some(t.as_str()), None),
        },
    };
    let mut rows = Vec::new();
    for n in s.nodes.iter().filter(|n| n.state != "shadow") {
        if node.is_some_and(|x| x != n.name) {
            continue;
        }
        for t in &n.params {
            if param.is_some_and(|p| p != t.name) {
                continue;
            }
            rows.push((n.name.clone(), t.clone()));
        }
    }
    if rows.is_empty() {
        let what = a.target.clone().unwrap_or_else(|| "this instance".into());
        return fail(
            2,
            format!(
                "{what} has no parameter that can be set while it runs (see `hil get --instance {}`)",
                a.instance
            ),
        );
    }
    if a.json {
        let v: Vec<_> = rows
            .iter()
            .map(|(n, t)| serde_json::json!({"node": n, "param": t.name, "value": t.value, "min": t.min, "max": t.max, "unit": t.unit}))
            .collect();
        println!("{}", serde_json::to_string_pretty(&v).expect("serialises"));
    } else {
        for (n, t) in rows {
            println!(
                "{n}.{} = {} {} (valid: {})",
                t.name,
                t.value,
                t.unit,
                t.range()
            );
        }
    }
    ExitCode::SUCCESS
}
