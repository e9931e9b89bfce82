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
use std::time::{Duration, Instant};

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
        private_dir(&base_dir())?;
        sweep(name);
        let dir = dir_of(name);
        let lock = lock_dir(name, &dir)?;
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
    use std::os::fd::AsRawFd;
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
        if name == except || !old {
            continue;
        }
        // Swept only with its lock held: a supervisor taking the name meanwhile waits
        // ([`lock_dir`]) instead of starting on files that are about to be removed.
        let Ok(f) = File::open(&lock) else {
            continue;
        };
        // SAFETY: flock on a file descriptor we own; released when `f` closes.
        if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            continue;
        }
        crate::bus::purge(&name);
        let _ = std::fs::remove_dir_all(e.path());
        drop(f);
    }
}

/// How long [`lock_dir`] waits for a lock that another process holds before it calls the
/// instance running: a sweep holds a killed run's lock for milliseconds, a run for its
/// whole length.
const LOCK_WAIT: Duration = Duration::from_millis(500);

/// Creates the folder of instance `name` and locks its `lock` file (held for the whole
/// run). A lock that a sweep of another supervisor holds is waited for; a lock taken on a
/// file that a sweep removed meanwhile (no longer the folder's `lock`) is taken again, on a
/// fresh folder.
fn lock_dir(name: &str, dir: &Path) -> Result<File> {
    use std::os::fd::AsRawFd;
    let until = Instant::now() + LOCK_WAIT;
    loop {
        let opened = private_dir(dir).and_then(|()| {
            std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(dir.join("lock"))
                .map_err(|e| anyhow!("cannot create the lock of instance `{name}`: {e}"))
        });
        let lock = match opened {
            Ok(l) => l,
            // The folder went between creating it and opening the lock: a sweep.
            Err(_) if Instant::now() < until => continue,
            Err(e) => return Err(e),
        };
        // SAFETY: flock on a file descriptor we own.
        if unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
            let ours = lock.metadata().ok().map(|m| (m.dev(), m.ino()));
            let at_path = std::fs::metadata(dir.join("lock"))
                .ok()
                .map(|m| (m.dev(), m.ino()));
            if ours.is_some() && ours == at_path {
                return Ok(lock);
            }
            continue;
        }
        if Instant::now() >= until {
            return Err(anyhow!(
                "instance `{name}` is already running; choose another name with --instance"
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsRawFd;

    fn unique(tag: &str) -> String {
        format!("u{}-{tag}", std::process::id())
    }

    /// A sweep holding a killed run's lock while it removes the folder: a supervisor taking
    /// the same name meanwhile waits, then takes a fresh folder whose lock is its own.
    #[test]
    fn a_take_during_a_sweep_waits_and_gets_a_fresh_folder() {
        let name = unique("sweep");
        let dir = dir_of(&name);
        private_dir(&base_dir()).unwrap();
        private_dir(&dir).unwrap();
        std::fs::write(dir.join("graph.ron"), "left by a killed run").unwrap();
        let held = File::create(dir.join("lock")).unwrap();
        // SAFETY: flock on a file descriptor we own.
        assert_eq!(
            unsafe { libc::flock(held.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) },
            0
        );
        let sweeper = {
            let dir = dir.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(100));
                std::fs::remove_dir_all(&dir).unwrap();
                drop(held);
            })
        };
        let taken = InstanceDir::take(&name).expect("taken once the sweep let go");
        sweeper.join().unwrap();
        let at_path = std::fs::metadata(dir.join("lock")).unwrap();
        let ours = taken._lock.metadata().unwrap();
        assert_eq!((ours.dev(), ours.ino()), (at_path.dev(), at_path.ino()));
        assert!(
            !dir.join("graph.ron").exists(),
            "the killed run's files are gone"
        );
        assert!(is_running(&name));
        drop(taken);
        assert!(!dir.exists());
    }

    /// A lock held for longer than a sweep takes is a running instance: refused.
    #[test]
    fn a_held_lock_is_a_running_instance() {
        let name = unique("held");
        let first = InstanceDir::take(&name).unwrap();
        let e = InstanceDir::take(&name).err().expect("refused").to_string();
        assert!(e.contains("is already running"), "{e}");
        drop(first);
        assert!(InstanceDir::take(&name).is_ok(), "free again once it ended");
    }
}
