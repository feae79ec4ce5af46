//! The background workers' share of the CPU: the hand search and the object detector run
//! beside the tracker, and the tracker's set rate is the one thing they may not take.
//!
//! Two mechanisms, both measured with the whole demo (BENCHMARKS.md "Hand search"):
//! - **Priority:** the workers' threads run at [`WORKER_NICE`] (Linux gives each thread its
//!   own nice value), so when the tracker's solver threads and a worker both want a core, the
//!   kernel gives the tracker about 10 parts in 11.
//! - **Pause:** [`LoopGate`] is closed while the tracker fits a set; the hand worker's search
//!   waits at its next checkpoint ([`dexrig_fit::acquire::Pace`], once per candidate pose) until
//!   the set is done, but never longer than [`MAX_PAUSE`]: on a machine too slow to ever leave
//!   the tracker idle, the search still gets one candidate per pause and finishes.

use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use dexrig_contract::clock::Clock;

/// The nice value of the worker threads (the tracker's stay at the process's own, usually 0).
pub const WORKER_NICE: i32 = 10;

/// The longest a checkpoint waits for the tracker to finish its set.
pub const MAX_PAUSE: Duration = Duration::from_millis(100);

/// Lowers the calling thread's priority to [`WORKER_NICE`] (only the calling thread: Linux
/// keeps a nice value per thread); a thread already at that nice value or lower in priority
/// is left as it is. A failure is logged and otherwise ignored: the worker then runs at the
/// tracker's priority, as before.
pub fn lower_this_thread() {
    let tid = rustix::thread::gettid();
    if rustix::process::getpriority_process(Some(tid)).is_ok_and(|n| n >= WORKER_NICE) {
        return;
    }
    if let Err(e) = rustix::process::setpriority_process(Some(tid), WORKER_NICE) {
        tracing::warn!("worker thread: could not lower its priority to nice {WORKER_NICE}: {e}");
    }
}

/// Open while the tracker waits for a set, closed while it fits one.
#[derive(Debug, Default)]
pub struct LoopGate {
    busy: Mutex<bool>,
    cv: Condvar,
}

impl LoopGate {
    /// A shared, open gate.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// The tracker starts fitting a set.
    pub fn close(&self) {
        if let Ok(mut b) = self.busy.lock() {
            *b = true;
        }
    }

    /// The tracker's set is done: waiting workers go on.
    pub fn open(&self) {
        if let Ok(mut b) = self.busy.lock() {
            *b = false;
        }
        self.cv.notify_all();
    }

    /// Waits while the gate is closed, at most `max`; returns whether it waited.
    pub fn wait_open(&self, max: Duration) -> bool {
        let Ok(g) = self.busy.lock() else {
            return false;
        };
        if !*g {
            return false;
        }
        let _ = self.cv.wait_timeout_while(g, max, |busy| *busy);
        true
    }
}

/// The hand worker's [`dexrig_fit::acquire::Pace`]: counts the candidates each job fits and,
/// live, holds the search at the gate while the tracker fits a set.
pub struct WorkerPace {
    gate: Option<(Arc<LoopGate>, Arc<dyn Clock>)>,
    candidates: std::cell::Cell<u64>,
    paused: std::cell::Cell<u64>,
    paused_ms: std::cell::Cell<f64>,
}

impl std::fmt::Debug for WorkerPace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerPace")
            .field("gated", &self.gate.is_some())
            .field("candidates", &self.candidates.get())
            .finish()
    }
}

/// What a job's checkpoints counted ([`WorkerPace::take`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Paced {
    /// Candidate poses fitted.
    pub candidates: u64,
    /// Checkpoints that waited for the tracker.
    pub paused: u64,
    /// Time spent waiting there (ms, the tracker's clock).
    pub paused_ms: f64,
}

impl WorkerPace {
    /// Counting only (lockstep: the worker runs in the tracker's own thread).
    pub fn counting() -> Self {
        Self {
            gate: None,
            candidates: std::cell::Cell::new(0),
            paused: std::cell::Cell::new(0),
            paused_ms: std::cell::Cell::new(0.0),
        }
    }

    /// Counting, and waiting at `gate` (waits timed by `clock`).
    pub fn gated(gate: Arc<LoopGate>, clock: Arc<dyn Clock>) -> Self {
        Self {
            gate: Some((gate, clock)),
            ..Self::counting()
        }
    }

    /// What the checkpoints counted since the last call; resets it.
    pub fn take(&self) -> Paced {
        Paced {
            candidates: self.candidates.take(),
            paused: self.paused.take(),
            paused_ms: self.paused_ms.take(),
        }
    }
}

impl dexrig_fit::acquire::Pace for WorkerPace {
    fn checkpoint(&self) {
        self.candidates.set(self.candidates.get() + 1);
        if let Some((g, clock)) = &self.gate {
            let t0 = clock.monotonic_ns();
            if g.wait_open(MAX_PAUSE) {
                self.paused.set(self.paused.get() + 1);
                self.paused_ms
                    .set(self.paused_ms.get() + clock.ms_since(t0));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dexrig_contract::clock::SystemClock;
    use dexrig_fit::acquire::Pace;

    #[test]
    fn a_checkpoint_waits_for_the_gate_to_open() {
        let gate = LoopGate::new();
        let clock: Arc<dyn Clock> = Arc::new(SystemClock);
        let pace = WorkerPace::gated(Arc::clone(&gate), Arc::clone(&clock));
        pace.checkpoint();
        assert_eq!(
            pace.take(),
            Paced {
                candidates: 1,
                ..Paced::default()
            },
            "an open gate does not hold"
        );
        gate.close();
        let (tx, rx) = std::sync::mpsc::channel();
        let g2 = Arc::clone(&gate);
        let c2 = Arc::clone(&clock);
        let t = std::thread::spawn(move || {
            let pace = WorkerPace::gated(g2, c2);
            // Held until the gate opens (or MAX_PAUSE, which the main thread does not wait for).
            pace.checkpoint();
            tx.send(pace.take()).unwrap();
        });
        // Open once the worker has reached the checkpoint or passed it.
        gate.open();
        t.join().unwrap();
        assert_eq!(rx.recv().unwrap().candidates, 1);
        // A closed gate that nobody opens still lets the search go on after MAX_PAUSE.
        gate.close();
        let pace = WorkerPace::gated(Arc::clone(&gate), clock);
        pace.checkpoint();
        pace.checkpoint();
        let got = pace.take();
        assert_eq!((got.candidates, got.paused), (2, 2));
        assert!(got.paused_ms > 0.0);
    }

    #[test]
    fn a_worker_thread_can_lower_its_priority() {
        let own = rustix::process::getpriority_process(Some(rustix::thread::gettid())).unwrap();
        let nice = std::thread::spawn(|| {
            lower_this_thread();
            rustix::process::getpriority_process(Some(rustix::thread::gettid())).unwrap()
        })
        .join()
        .unwrap();
        assert_eq!(nice, WORKER_NICE.max(own));
        // The calling thread is untouched.
        let after = rustix::process::getpriority_process(Some(rustix::thread::gettid())).unwrap();
        assert_eq!(after, own);
    }
}
