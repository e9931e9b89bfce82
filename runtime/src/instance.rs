//! The files of a running instance, in a folder of this user's alone.
//!
//! `$XDG_RUNTIME_DIR/hil` (where set) or `/tmp/hil-<uid>` holds one folder per running
//! instance, mode 0700, with:
//! - `lock`: held (flock) by the supervisor for the whole run, so a name runs once;
//! - `graph.ron`: the resolved graph the children read (`graph.json`: the same for peers
//!   in other languages);
//! - `failure.NODE.GEN`: the cause a failing node leaves for the supervisor to report.
//!
//! The supervisor removes the folder when the run ends.

use anyhow::{Result, anyhow};
use std::fs::File;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The folder of this user's instances.
pub fn base_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("XDG_RUNTIME_DIR")
        && Path::new(&d).is_dir()
    {
        return Path::new(&d).join("hil");
    }
    // SAFETY: getuid has no preconditions.
    let uid = unsafe { libc::getuid() };
    std::env::temp_dir().join(format!("hil-{uid}"))
}

/// Creates `dir` with mode 0700 if needed, and checks that it is this user's and nobody
/// else's (a folder another user prepared in /tmp must not be trusted).
fn private_dir(dir: &Path) -> Result<()> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(anyhow!("cannot create {}: {e}", dir.display())),
    }
    let meta = std::fs::symlink_metadata(dir)
        .map_err(|e| anyhow!("cannot inspect {}: {e}", dir.display()))?;
    // SAFETY: getuid has no preconditions.
    let uid = unsafe { libc::getuid() };
    if !meta.is_dir() || meta.uid() != uid {
        return Err(anyhow!(
            "{} is not a folder owned by this user; remove it",
            dir.display()
        ));
    }
    if meta.mode() & 0o077 != 0 {
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
            .map_err(|e| anyhow!("cannot restrict {}: {e}", dir.display()))?;
    }
    Ok(())
}

/// The folder of instance `name` (it exists only while the instance runs).
pub fn dir_of(name: &str) -> PathBuf {
    base_dir().join(name)
}

/// Where node `node` in generation `generation` of instance `name` leaves its failure.
pub fn failure_file(name: &str, node: &str, generation: u32) -> PathBuf {
    dir_of(name).join(format!("failure.{node}.{generation}"))
}

/// The entry the supervisor hands generation `generation` of node `node` of instance
/// `name` (a restart or a swap): it lives as long as that generation's process.
pub fn node_file(name: &str, node: &str, generation: u32) -> PathBuf {
    dir_of(name).join(format!("node.{node}.{generation}.ron"))
}

/// A failure note left by a node, taken (read and removed).
pub fn take_failure(name: &str, node: &str, generation: u32) -> Option<String> {
    let p = failure_file(name, node, generation);
    let text = std::fs::read_to_string(&p).ok()?;
    let _ = std::fs::remove_file(&p);
    let text = text.trim();
    (!text.is_empty()).then(|| text.to_string())
}

/// A running instance's folder, held by its supervisor: locked while it lives, removed
/// when it is dropped.
pub struct InstanceDir {
    /// Instance name.
    pub name: String,
    /// The folder.
    pub dir: PathBuf,
    _lock: File,
    /// The trace this run writes, locked so that no other run writes it at the same time.
    trace: Option<File>,
}

impl InstanceDir {
    /// Takes instance `name`: creates its folder and locks it; an error when it runs.
    /// Folders that runs killed with SIGKILL left behind (nobody holds their lock) are
    /// removed on the way, with their iceoryx2 files.
    pub fn take(name: &str) -> Result<InstanceDir> {
        use std::os::fd::AsRawFd;
        private_dir(&base_dir())?;
        sweep(name);
        let dir = dir_of(name);
        private_dir(&dir)?;
        let lock = File::create(dir.join("lock"))
            .map_err(|e| anyhow!("cannot create the lock of instance `{name}`: {e}"))?;
        // SAFETY: flock on a file descriptor we own.
        if unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            return Err(anyhow!(
                "instance `{name}` is already running; choose another name with --instance"
            ));
        }
        // Left-overs of a run that was killed: nobody uses them now (we hold the lock).
        if let Ok(rd) = std::fs::read_dir(&dir) {
            for e in rd.flatten() {
                if e.file_name() != "lock" {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        Ok(InstanceDir {
            name: name.to_string(),
            dir,
            _lock: lock,
            trace: None,
        })
    }

    /// Claims the trace file `path` for this run: refused while another running instance
    /// writes it (the file is locked while a run holds it).
    pub fn claim_trace(&mut self, path: &Path) -> Result<()> {
        use std::os::fd::AsRawFd;
        if let Some(d) = path.parent() {
            let _ = std::fs::create_dir_all(d);
        }
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| anyhow!("cannot open the trace {}: {e}", path.display()))?;
        // SAFETY: flock on a file descriptor we own.
        if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let who = running()
                .into_iter()
                .filter(|n| n != &self.name)
                .find(|n| {
                    std::fs::read_to_string(dir_of(n).join("trace"))
                        .is_ok_and(|t| Path::new(t.trim()) == path)
                })
                .map(|n| format!("instance `{n}`"))
                .unwrap_or_else(|| "another running instance".into());
            return Err(anyhow!(
                "the trace {} is being written by {who}; give this run another path with --trace",
                path.display()
            ));
        }
        let _ = std::fs::write(self.dir.join("trace"), path.display().to_string());
        self.trace = Some(f);
        Ok(())
    }

    /// The resolved graph the children read.
    pub fn graph_file(&self) -> PathBuf {
        self.dir.join("graph.ron")
    }
}

impl Drop for InstanceDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Removes the folders (and iceoryx2 files) of instances that no supervisor holds, but for
/// `except` and folders younger than a few seconds (a run that is just starting).
fn sweep(except: &str) {
    let Ok(rd) = std::fs::read_dir(base_dir()) else {
        return;
    };
    for e in rd.flatten() {
        let Ok(name) = e.file_name().into_string() else {
            continue;
        };
        let lock = e.path().join("lock");
        let old = std::fs::metadata(&lock)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age > std::time::Duration::from_secs(5));
        if name != except && old && !is_running(&name) {
            let _ = std::fs::remove_dir_all(e.path());
            crate::bus::purge(&name);
        }
    }
}

/// Whether instance `name` is running (its lock is held).
pub fn is_running(name: &str) -> bool {
    use std::os::fd::AsRawFd;
    let Ok(f) = File::open(dir_of(name).join("lock")) else {
        return false;
    };
    // SAFETY: flock on a file descriptor we own; released when `f` closes.
    unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_SH | libc::LOCK_NB) != 0 }
}

/// Names of this user's running instances, sorted.
pub fn running() -> Vec<String> {
    let mut out: Vec<String> = std::fs::read_dir(base_dir())
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| is_running(n))
        .collect();
    out.sort();
    out
}
