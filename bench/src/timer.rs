//! The timer alone, in the manner of cyclictest: an absolute `clock_nanosleep` loop at the
//! rate, and how late each wake-up is. Nothing a runtime does can be earlier than its
//! timer, so a cycle this loop misses is the machine's, not the graph's.

use hil_runtime::clock::{now_ns, wait_until_ns};

/// What the timer loop measured.
pub struct TimerRun {
    /// Wake-up latency after the scheduled time, ns.
    pub latency: hdrhistogram::Histogram<u64>,
    /// Wake-ups later than the deadline.
    pub misses: u64,
}

/// Sleeps until t₀ + k·T for `cycles` cycles at `rate_hz`, `spin_ns` of it spinning (as a
/// hybrid or spinning wait strategy would); counts wake-ups later than `deadline_ns`.
pub fn run(rate_hz: f64, cycles: u64, deadline_ns: u64, spin_ns: u64) -> TimerRun {
    let period = (1e9 / rate_hz).round() as u64;
    let mut hist = hil_runtime::summary::histogram();
    let mut misses = 0;
    let t0 = now_ns() + 1_000_000;
    for k in 0..cycles {
        let t = t0 + k * period;
        wait_until_ns(t, spin_ns);
        let late = now_ns().saturating_sub(t);
        hist.saturating_record(late.max(1));
        if late > deadline_ns {
            misses += 1;
        }
    }
    TimerRun {
        latency: hist,
        misses,
    }
}
