//! Host clocks (ns).

use rustix::time::{clock_gettime, ClockId};

fn ns(c: ClockId) -> i128 {
    let t = clock_gettime(c);
    i128::from(t.tv_sec) * 1_000_000_000 + i128::from(t.tv_nsec)
}

/// CLOCK_MONOTONIC (ns).
pub fn monotonic_ns() -> u64 {
    u64::try_from(ns(ClockId::Monotonic)).unwrap_or(0)
}

/// CLOCK_REALTIME − CLOCK_MONOTONIC (ns): add to a monotonic time to get wall time.
pub fn realtime_offset_ns() -> i64 {
    i64::try_from(ns(ClockId::Realtime) - ns(ClockId::Monotonic)).unwrap_or(0)
}
