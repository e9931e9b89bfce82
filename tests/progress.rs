//! Progress bars: drawn on a terminal (a pseudo-terminal here), absent from pipes.

mod common;
use common::*;
use std::io::Read;
use std::os::fd::{FromRawFd, OwnedFd};
use std::process::Stdio;

/// A lockstep run of the quickstart for `seconds` of simulated time, its trace in `dir`.
fn lockstep(dir: &std::path::Path, inst: &str, seconds: &str) -> Vec<String> {
    quickstart("lockstep", "duration", seconds, inst, &dir.join("t.csv"))
}

#[test]
fn a_pipe_gets_no_progress_bar() {
    let dir = scratch("progress-pipe");
    let inst = instance("progress-pipe");
    let o = run_owned(&lockstep(&dir, &inst, "2"));
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        !err.contains('\r') && !err.contains('\u{1b}') && !err.contains('░'),
        "no bar in a pipe: {err:?}"
    );
    assert!(
        stdout(&o).contains("summary: 2000 cycles"),
        "{}",
        stdout(&o)
    );
    assert_clean(&inst);
}

#[test]
fn a_terminal_gets_a_progress_bar_that_is_cleared_at_the_end() {
    let dir = scratch("progress-tty");
    let inst = instance("progress-tty");
    let mut fds = [-1, -1];
    let size = libc::winsize {
        ws_row: 24,
        ws_col: 100,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: openpty writes two descriptors into the given places; the other arguments
    // may be null.
    let r = unsafe {
        libc::openpty(
            &mut fds[0],
            &mut fds[1],
            std::ptr::null_mut(),
            std::ptr::null(),
            &size,
        )
    };
    assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both descriptors were just opened and are owned here alone.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    let child = hil()
        .args(lockstep(&dir, &inst, "20"))
        .current_dir(root())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(slave))
        .spawn()
        .expect("hil starts");
    track(&child);
    let mut screen = Vec::new();
    let mut m = std::fs::File::from(master);
    let mut buf = [0u8; 4096];
    // The terminal ends (EIO) when the last process holding the slave side exits.
    while let Ok(n) = m.read(&mut buf) {
        if n == 0 {
            break;
        }
        screen.extend_from_slice(&buf[..n]);
    }
    let o = child.wait_with_output().unwrap();
    let screen = String::from_utf8_lossy(&screen);
    assert!(o.status.success(), "{screen}");
    // A bar with the count of the run's 20 000 cycles, cleared at the end.
    assert!(screen.contains("/20000 cycles"), "{screen:?}");
    assert!(screen.contains('░') || screen.contains('█'), "{screen:?}");
    let last = screen.rsplit("\u{1b}[2K").next().unwrap_or("");
    assert!(
        screen.contains("trace: 20000 cycles written") && !last.contains("/20000 cycles"),
        "the bar is cleared before the summary: {screen:?}"
    );
    assert!(
        stdout(&o).contains("summary: 20000 cycles"),
        "{}",
        stdout(&o)
    );
    assert_clean(&inst);
}
