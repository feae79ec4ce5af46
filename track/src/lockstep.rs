//! A worker in lockstep with the tracker, on a thread of its own: what `dexrig fit` runs the
//! hand search and the object detector on. A job is handed over on the set the live run sent
//! it and runs beside the tracker's next sets; its result is taken on exactly the set the
//! recording names (`worker_taken`, `detect_taken`), the tracker waiting for it there if it
//! is not done yet, or on the set after the job when the recording does not say. So the fit
//! is the same as running the job in the tracker's own thread, set for set (the job depends
//! only on its inputs and the jobs before it), but a search of a second or more no longer
//! stops the fit of every set after it.

/// One job in flight at most; `J` jobs in, `D` results out.
pub struct Lockstep<J, D> {
    tx: crossbeam_channel::Sender<J>,
    rx: crossbeam_channel::Receiver<D>,
    in_flight: bool,
    /// Detached: it ends by itself once its channels close.
    _thread: std::thread::JoinHandle<()>,
}

impl<J: Send + 'static, D: Send + 'static> Lockstep<J, D> {
    /// Starts the thread `name`, running `run` on each job.
    ///
    /// # Errors
    /// The thread could not be spawned.
    pub fn start(
        name: &str,
        mut run: impl FnMut(J) -> D + Send + 'static,
    ) -> std::io::Result<Self> {
        let (tx, job_rx) = crossbeam_channel::bounded::<J>(1);
        let (res_tx, rx) = crossbeam_channel::bounded::<D>(1);
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                while let Ok(job) = job_rx.recv() {
                    if res_tx.send(run(job)).is_err() {
                        break;
                    }
                }
            })?;
        Ok(Self {
            tx,
            rx,
            in_flight: false,
            _thread: thread,
        })
    }

    /// Hands over a job; false while one is in flight (its result not yet taken), or when the
    /// thread has ended.
    pub fn send(&mut self, job: J) -> bool {
        if self.in_flight || self.tx.send(job).is_err() {
            return false;
        }
        self.in_flight = true;
        true
    }

    /// The result to take on this set: `taken` is what the recording says of it (`Some(false)`:
    /// not here; `Some(true)` or `None`: here, waiting for the job if it still runs). `None`
    /// when no job is in flight or the thread has ended.
    pub fn take(&mut self, taken: Option<bool>) -> Option<D> {
        if !self.in_flight || taken == Some(false) {
            return None;
        }
        self.in_flight = false;
        self.rx.recv().ok()
    }

    /// Drops the job in flight, once it is done (a snapshot restored).
    pub fn forget(&mut self) {
        if std::mem::take(&mut self.in_flight) {
            let _ = self.rx.recv();
        }
    }
}

/// How the hand worker (search, refine, check, shape estimate) runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorkerMode {
    /// In a thread of its own, beside the tracker; results are taken on the first set after
    /// they are done (live).
    Thread,
    /// On a thread of its own from the set the job is sent (this module); its result
    /// is taken on the set [`crate::tracker::Replayed::worker_taken`] names, the tracker waiting for it there,
    /// or on the next set (offline, repeatable).
    Lockstep,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_result_is_taken_only_where_the_recording_says() {
        let (go_tx, go_rx) = crossbeam_channel::bounded::<()>(8);
        let mut w = Lockstep::start("test-lockstep", move |x: u32| {
            go_rx.recv().unwrap();
            x * 2
        })
        .unwrap();
        assert!(w.send(3));
        assert!(!w.send(4), "one job in flight");
        go_tx.send(()).unwrap();
        assert_eq!(w.take(Some(false)), None, "not on this set");
        assert_eq!(w.take(Some(true)), Some(6));
        assert_eq!(w.take(None), None, "nothing in flight");
        assert!(w.send(5));
        go_tx.send(()).unwrap();
        assert_eq!(w.take(None), Some(10), "unrecorded: the next set");
        assert!(w.send(7));
        go_tx.send(()).unwrap();
        w.forget();
        assert_eq!(w.take(Some(true)), None);
        assert!(w.send(1));
    }
}
