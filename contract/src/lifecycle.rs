//! Process lifecycle shared by the rig's processes: `--parent-pid`, so that a process whose
//! launcher died (even by SIGKILL, when no handler of the launcher can run) stops on its own
//! instead of running on as an orphan re-parented to init.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How often the parent is checked.
pub const PARENT_POLL: Duration = Duration::from_millis(200);

/// Why [`watch_parent`] could not start.
#[derive(Debug, thiserror::Error)]
pub enum ParentError {
    /// `--parent-pid` names a process that is not this one's parent.
    #[error("--parent-pid {pid}: this process's parent is {actual}")]
    NotParent {
        /// The pid given.
        pid: u32,
        /// The actual parent ("none" when there is none).
        actual: String,
    },
    /// The watching thread could not be started.
    #[error("--parent-pid {pid}: cannot start its thread: {reason}")]
    Thread {
        /// The pid given.
        pid: u32,
        /// The OS error.
        reason: String,
    },
}

/// This process's parent pid, if any.
pub fn parent_pid() -> Option<u32> {
    rustix::process::getppid().and_then(|p| u32::try_from(p.as_raw_nonzero().get()).ok())
}

/// Starts a thread that sets `stop` once `pid` is no longer this process's parent (an orphan is
/// re-parented to init or a subreaper, so the parent pid changes when the launcher dies). It
/// checks every [`PARENT_POLL`] and ends when `stop` is set by anyone.
///
/// # Errors
/// `pid` is not the parent now, or the thread cannot be started.
pub fn watch_parent(pid: u32, stop: Arc<AtomicBool>) -> Result<(), ParentError> {
    if parent_pid() != Some(pid) {
        return Err(ParentError::NotParent {
            pid,
            actual: parent_pid().map_or("none".to_owned(), |p| p.to_string()),
        });
    }
    std::thread::Builder::new()
        .name("parent-watch".into())
        .spawn(move || loop {
            if parent_pid() != Some(pid) {
                say_parent_gone(pid);
                stop.store(true, Ordering::Relaxed);
                return;
            }
            if stop.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(PARENT_POLL);
        })
        .map_err(|e| ParentError::Thread {
            pid,
            reason: e.to_string(),
        })?;
    Ok(())
}

/// The one line a process prints when its launcher is gone (ipc-schema has no logging
/// dependency; stderr is where every rig process logs).
fn say_parent_gone(pid: u32) {
    eprintln!("--parent-pid {pid}: the parent exited; stopping");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pid_that_is_not_the_parent_is_refused_by_name() {
        let stop = Arc::new(AtomicBool::new(false));
        let own = std::process::id();
        let e = watch_parent(own, stop).map(|()| "started").unwrap_err();
        assert!(
            e.to_string().contains(&format!("--parent-pid {own}")),
            "{e}"
        );
    }

    #[test]
    fn the_real_parent_is_accepted_and_the_watch_ends_on_stop() {
        let stop = Arc::new(AtomicBool::new(false));
        let Some(ppid) = parent_pid() else {
            eprintln!("skipping: this test process has no parent pid");
            return;
        };
        assert!(watch_parent(ppid, Arc::clone(&stop)).is_ok());
        stop.store(true, Ordering::Relaxed);
    }
}
