//! Host clocks (ns): the frame headers' timebase, defined once in `dexrig_ipc_schema::clock`;
//! and the stop-aware sleep every wait of a capture process uses.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use dexrig_ipc_schema::clock::{monotonic_ns, realtime_offset_ns, Clock, SystemClock};

/// The longest slice a stop-aware sleep sleeps before it looks at the stop flag again (100 ms):
/// a SIGINT/SIGTERM is honoured within about this long in every wait.
pub const STOP_POLL: Duration = Duration::from_millis(100);

/// Sleeps for `d`, in slices of at most [`STOP_POLL`], and returns early once `stop` is set.
/// Returns `true` when the whole `d` was slept, `false` when `stop` cut it short (or was
/// already set).
pub fn sleep_unless_stopped(d: Duration, stop: &AtomicBool) -> bool {
    let Some(end) = Instant::now().checked_add(d) else {
        // Longer than the clock can represent: sleep until stopped.
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(STOP_POLL);
        }
        return false;
    };
    loop {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        let now = Instant::now();
        if now >= end {
            return true;
        }
        std::thread::sleep((end - now).min(STOP_POLL));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_stop_cuts_a_long_sleep_short() {
        let stop = Arc::new(AtomicBool::new(false));
        let s = Arc::clone(&stop);
        let t = std::thread::spawn(move || sleep_unless_stopped(Duration::from_secs(3600), &s));
        std::thread::sleep(Duration::from_millis(50));
        stop.store(true, Ordering::Relaxed);
        // A hang (the sleep not looking at the flag) would block this join for an hour.
        assert!(!t.join().unwrap());
        assert!(!sleep_unless_stopped(Duration::MAX, &stop));
        let go = AtomicBool::new(false);
        assert!(sleep_unless_stopped(Duration::from_millis(1), &go));
    }
}
