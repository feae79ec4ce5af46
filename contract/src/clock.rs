//! The timebase of [`crate::FrameHeader`] (`capture_mono_ns`, …): CLOCK_MONOTONIC in ns, and
//! the offset that turns it into wall time. [`Clock`] is that timebase as something code is
//! given rather than reads: the daemon gets [`SystemClock`]; offline fitting and tests get a
//! [`MockClock`] that only moves when told (copper-rs `cu29_clock`'s mock clock is the model).

use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::Arc;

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
    // The two clocks cannot be read at once: a read of CLOCK_REALTIME bracketed by two of
    // CLOCK_MONOTONIC, three times, and the narrowest bracket taken. A process preempted
    // between two reads (a loaded machine) would otherwise be off by the preemption, for
    // every time it converts with that offset.
    let mut best: Option<(i128, i128)> = None;
    for _ in 0..3 {
        let m0 = ns(ClockId::Monotonic);
        let r = ns(ClockId::Realtime);
        let m1 = ns(ClockId::Monotonic);
        let width = m1 - m0;
        if best.is_none_or(|(w, _)| width < w) {
            best = Some((width, r - (m0 + m1) / 2));
        }
    }
    best.and_then(|(_, o)| i64::try_from(o).ok()).unwrap_or(0)
}

/// A source of time for code that must not read the host's clock itself.
pub trait Clock: Send + Sync {
    /// Monotonic time (ns), the timebase of frame headers.
    fn monotonic_ns(&self) -> u64;
    /// Wall time minus monotonic time (ns).
    fn realtime_offset_ns(&self) -> i64;
    /// Milliseconds since `start_ns` (a value of [`Clock::monotonic_ns`]); 0 if it is later.
    fn ms_since(&self, start_ns: u64) -> f64 {
        self.monotonic_ns().saturating_sub(start_ns) as f64 * 1e-6
    }
}

/// The host's clocks.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn monotonic_ns(&self) -> u64 {
        monotonic_ns()
    }
    fn realtime_offset_ns(&self) -> i64 {
        realtime_offset_ns()
    }
}

/// A clock that moves only when set or advanced; clones share the same time.
#[derive(Debug, Clone, Default)]
pub struct MockClock {
    now: Arc<AtomicU64>,
    offset: Arc<AtomicI64>,
}

impl MockClock {
    /// A clock at `now_ns` with a wall-time offset of `offset_ns`.
    pub fn new(now_ns: u64, offset_ns: i64) -> Self {
        Self {
            now: Arc::new(AtomicU64::new(now_ns)),
            offset: Arc::new(AtomicI64::new(offset_ns)),
        }
    }

    /// Sets the time (ns).
    pub fn set(&self, now_ns: u64) {
        self.now.store(now_ns, Ordering::SeqCst);
    }

    /// Moves the time on by `ns`.
    pub fn advance(&self, ns: u64) {
        self.now.fetch_add(ns, Ordering::SeqCst);
    }
}

impl Clock for MockClock {
    fn monotonic_ns(&self) -> u64 {
        self.now.load(Ordering::SeqCst)
    }
    fn realtime_offset_ns(&self) -> i64 {
        self.offset.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mock_clock_moves_only_when_told_and_its_clones_share_it() {
        let c = MockClock::new(1_000, -5);
        let d = c.clone();
        assert_eq!(c.monotonic_ns(), 1_000);
        c.advance(2_500_000);
        assert_eq!(d.monotonic_ns(), 2_501_000);
        assert_eq!(d.ms_since(1_000), 2.5);
        d.set(10);
        assert_eq!((c.monotonic_ns(), c.realtime_offset_ns()), (10, -5));
        assert_eq!(c.ms_since(1_000), 0.0);
    }

    #[test]
    fn the_system_clock_is_monotonic() {
        let a = SystemClock.monotonic_ns();
        let b = SystemClock.monotonic_ns();
        assert!(b >= a && a > 0);
    }
}
