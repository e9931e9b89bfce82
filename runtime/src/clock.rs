//! The monotonic clock the supervisor and nodes share (CLOCK_MONOTONIC, ns), and absolute
//! sleeps in the style of `clock_nanosleep(TIMER_ABSTIME)`: cycle k starts at t₀ + k·T
//! without drift.

/// Now on CLOCK_MONOTONIC, ns.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the valid timespec we pass.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `t_ns` (returns at once if it has passed).
pub fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: clock_nanosleep reads the valid timespec; the remainder pointer may be null
        // with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Waits until `t_ns`: sleeps until `spin_ns` before it, then spins the rest (spin_ns = 0:
/// pure sleep).
pub fn wait_until_ns(t_ns: u64, spin_ns: u64) {
    if spin_ns > 0 {
        sleep_until_ns(t_ns.saturating_sub(spin_ns));
        while now_ns() < t_ns {
            std::hint::spin_loop();
        }
    } else {
        sleep_until_ns(t_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_until_does_not_return_early() {
        let t = now_ns() + 2_000_000;
        sleep_until_ns(t);
        assert!(now_ns() >= t);
        let t = now_ns() + 1_000_000;
        wait_until_ns(t, 200_000);
        assert!(now_ns() >= t);
    }
}
