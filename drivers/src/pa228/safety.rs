//! The safety net: zero current written from wherever the normal path cannot.
//!
//! A [`ZeroWriter`] holds its own duplicates of the DAC value files and the zero-current
//! codes already formatted, and writes them with `pwrite`, which is async-signal-safe. It is
//! shared by
//!
//! - a SIGINT/SIGTERM handler (which also latches: from then on the I/O object writes only
//!   zero; the process's owner still decides when to exit, e.g. the node runtime on its
//!   stop flag). A supervisor killed with SIGKILL reaches this path too: its children get
//!   SIGTERM from `PR_SET_PDEATHSIG`;
//! - a panic hook (any thread, also with `panic = "abort"`), which latches too;
//! - a dead-man thread: when no command has been written for the watchdog time while the
//!   outputs are not at zero, it writes zero (the next command drives again).
//!
//! SIGKILL of the driver process itself cannot be caught: the DAC then holds its last code.
//! The e-stop input (and a hardware watchdog where the DAC has one) covers that case.

use signal_hook::SigId;
use std::fs::File;
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Once, Weak};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Why the outputs were latched at zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LatchReason {
    /// SIGINT or SIGTERM arrived.
    Signal,
    /// A thread panicked.
    Panic,
}

/// Writes the zero-current codes to duplicated DAC descriptors; usable from a signal
/// handler.
#[derive(Debug)]
pub struct ZeroWriter {
    entries: Vec<(File, [u8; 24], usize)>,
    latched: AtomicU8,
}

const NOT_LATCHED: u8 = 0;

impl ZeroWriter {
    /// A writer for `(file, zero code)` pairs; the files are duplicated.
    pub fn new(files: &[(&File, i64)]) -> std::io::Result<ZeroWriter> {
        let mut entries = Vec::with_capacity(files.len());
        for (f, code) in files {
            let mut buf = [0u8; 24];
            let n = super::sysfs::format_i64(*code, &mut buf);
            entries.push((f.try_clone()?, buf, n));
        }
        Ok(ZeroWriter {
            entries,
            latched: AtomicU8::new(NOT_LATCHED),
        })
    }

    /// Writes every zero code (async-signal-safe: one `pwrite` per file, no allocation).
    pub fn zero(&self) {
        for (f, buf, n) in &self.entries {
            // SAFETY: the descriptor is owned by `f` and open; `buf` holds `n` valid bytes.
            unsafe {
                libc::pwrite(f.as_raw_fd(), buf.as_ptr().cast(), *n, 0);
            }
        }
    }

    /// Latches the outputs at zero for `reason` (the first reason is kept).
    pub fn latch(&self, reason: LatchReason) {
        let code = match reason {
            LatchReason::Signal => 1,
            LatchReason::Panic => 2,
        };
        let _ =
            self.latched
                .compare_exchange(NOT_LATCHED, code, Ordering::SeqCst, Ordering::SeqCst);
    }

    /// Why the outputs are latched, if they are.
    pub fn latched(&self) -> Option<LatchReason> {
        match self.latched.load(Ordering::SeqCst) {
            1 => Some(LatchReason::Signal),
            2 => Some(LatchReason::Panic),
            _ => None,
        }
    }
}

/// Every live writer, for the panic hook.
static WRITERS: Mutex<Vec<Weak<ZeroWriter>>> = Mutex::new(Vec::new());
static PANIC_HOOK: Once = Once::new();

fn writers() -> std::sync::MutexGuard<'static, Vec<Weak<ZeroWriter>>> {
    WRITERS.lock().unwrap_or_else(|p| p.into_inner())
}

fn install_panic_hook() {
    PANIC_HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            for w in writers().iter().filter_map(Weak::upgrade) {
                w.latch(LatchReason::Panic);
                w.zero();
            }
            previous(info);
        }));
    });
}

/// What the dead-man thread watches.
#[derive(Debug)]
struct Deadman {
    start: Instant,
    /// ns since `start` of the last command.
    last_ns: AtomicU64,
    /// True while the last command was not the zero code.
    armed: AtomicBool,
    shutdown: AtomicBool,
}

/// The signal handlers, the panic-hook registration and the dead-man thread of one I/O
/// object; dropping it removes them.
#[derive(Debug)]
pub struct SafetyNet {
    writer: Arc<ZeroWriter>,
    signals: Vec<SigId>,
    deadman: Arc<Deadman>,
    thread: Option<JoinHandle<()>>,
}

impl SafetyNet {
    /// Installs the net around `writer`, with a dead-man time of `watchdog` s.
    pub fn install(writer: ZeroWriter, watchdog: f64) -> std::io::Result<SafetyNet> {
        let writer = Arc::new(writer);
        let mut signals = Vec::new();
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            let w = writer.clone();
            // SAFETY: the action only stores an atomic and calls pwrite (async-signal-safe).
            let id = unsafe {
                signal_hook::low_level::register(sig, move || {
                    w.latch(LatchReason::Signal);
                    w.zero();
                })
            }?;
            signals.push(id);
        }
        install_panic_hook();
        {
            let mut all = writers();
            all.retain(|w| w.strong_count() > 0);
            all.push(Arc::downgrade(&writer));
        }
        let deadman = Arc::new(Deadman {
            start: Instant::now(),
            last_ns: AtomicU64::new(0),
            armed: AtomicBool::new(false),
            shutdown: AtomicBool::new(false),
        });
        let timeout_ns = (watchdog * 1e9) as u64;
        let period = Duration::from_nanos((timeout_ns / 4).clamp(200_000, 50_000_000));
        let (d, w) = (deadman.clone(), writer.clone());
        let thread = std::thread::Builder::new()
            .name("pa228-deadman".into())
            .spawn(move || {
                while !d.shutdown.load(Ordering::SeqCst) {
                    std::thread::park_timeout(period);
                    let now = d.start.elapsed().as_nanos() as u64;
                    let last = d.last_ns.load(Ordering::SeqCst);
                    if d.armed.load(Ordering::SeqCst) && now.saturating_sub(last) > timeout_ns {
                        w.zero();
                        d.armed.store(false, Ordering::SeqCst);
                        eprintln!(
                            "warning: pa228: no command for {watchdog} s; outputs at zero current"
                        );
                    }
                }
            })?;
        Ok(SafetyNet {
            writer,
            signals,
            deadman,
            thread: Some(thread),
        })
    }

    /// The shared writer.
    pub fn writer(&self) -> &ZeroWriter {
        &self.writer
    }

    /// Tells the dead-man thread that a command was written; `armed` when it was not zero.
    pub fn feed(&self, armed: bool) {
        let d = &self.deadman;
        d.last_ns
            .store(d.start.elapsed().as_nanos() as u64, Ordering::SeqCst);
        d.armed.store(armed, Ordering::SeqCst);
    }
}

impl Drop for SafetyNet {
    fn drop(&mut self) {
        for id in self.signals.drain(..) {
            signal_hook::low_level::unregister(id);
        }
        self.deadman.shutdown.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
        let me = Arc::as_ptr(&self.writer);
        writers().retain(|w| w.strong_count() > 0 && w.as_ptr() != me);
    }
}
