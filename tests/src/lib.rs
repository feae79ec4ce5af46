//! End-to-end tests live in `tests/tests/`. They start `dexrig-fitd` and `dexrig-capture` from
//! the workspace's target directory as real processes (`scripts/test.sh` builds them first;
//! a test fails, not skips, when they are missing), each run under its own rig id so parallel
//! tests never share services, and read the recordings back with the Python `mcap` package
//! (`$DEXRIG_PYTHON`, set up by `scripts/setup-pyreader.sh`) and the Rust `mcap` crate.

use std::path::{Path, PathBuf};

/// The Python interpreter of the `mcap` reader venv: `$DEXRIG_PYTHON`, else
/// `target/py-mcap/bin/python`.
///
/// # Panics
/// When neither exists, with the command that creates it (a test must not skip silently).
pub fn python_reader() -> PathBuf {
    if let Ok(p) = std::env::var("DEXRIG_PYTHON") {
        return PathBuf::from(p);
    }
    let local = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/py-mcap/bin/python");
    assert!(
        local.is_file(),
        "the Python mcap reader is missing: run scripts/setup-pyreader.sh (scripts/test.sh does), or set DEXRIG_PYTHON"
    );
    local
}

/// `tests/py/read_mcap.py`, the independent reader.
pub fn read_mcap_script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("py/read_mcap.py")
}

/// One `/fit/poses` message of a recording: the fields the end-to-end tests count with.
#[derive(Debug, Clone, PartialEq)]
pub struct FitPose {
    /// Frame-set sequence.
    pub sequence: u64,
    /// Frame slot.
    pub frame_slot: u64,
    /// Serials of the cameras in the set.
    pub cameras_present: Vec<String>,
    /// Serials of the cameras missing from it.
    pub cameras_missing: Vec<String>,
    /// Points fitted.
    pub points: usize,
    /// The point budget in force for the set.
    pub budget_points: usize,
}

/// The `/fit/poses` messages of `path` in file order, read linearly with the Rust `mcap` crate
/// as far as the file is readable (a cut file gives the messages before the cut).
///
/// # Panics
/// When the file cannot be read or a pose message is not the JSON the daemon writes.
pub fn fit_poses(path: &Path) -> Vec<FitPose> {
    json_messages(path, "/fit/poses")
        .into_iter()
        .map(|j| {
            let names = |k: &str| -> Vec<String> {
                j[k].as_array()
                    .map(|a| {
                        a.iter()
                            .filter_map(|v| v.as_str().map(str::to_owned))
                            .collect()
                    })
                    .unwrap_or_default()
            };
            let num = |k: &str| {
                j[k].as_u64()
                    .unwrap_or_else(|| panic!("{}: /fit/poses without {k}: {j}", path.display()))
            };
            FitPose {
                sequence: num("sequence"),
                frame_slot: num("frame_slot"),
                cameras_present: names("cameras_present"),
                cameras_missing: names("cameras_missing"),
                points: num("points") as usize,
                budget_points: num("budget_points") as usize,
            }
        })
        .collect()
}

/// `text` without ANSI escape sequences (the processes' logs may be coloured).
pub fn strip_ansi(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            if chars.peek() == Some(&'[') {
                chars.next();
                for d in chars.by_ref() {
                    if d.is_ascii_alphabetic() {
                        break;
                    }
                }
            }
            continue;
        }
        out.push(c);
    }
    out
}

/// The value of `key=<integer>` on the last line of `log` that contains `marker`.
pub fn log_field(log: &str, marker: &str, key: &str) -> Option<u64> {
    let clean = strip_ansi(log);
    let line = clean.lines().rev().find(|l| l.contains(marker))?;
    let pat = format!("{key}=");
    let at = line.find(&pat)? + pat.len();
    let digits: String = line[at..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    digits.parse().ok()
}

/// The JSON messages on `topic` of `path` in file order, read linearly with the Rust `mcap`
/// crate as far as the file is readable (a crashed recording gives those before the cut).
///
/// # Panics
/// When the file cannot be read or a message is not JSON.
pub fn json_messages(path: &Path, topic: &str) -> Vec<serde_json::Value> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = Vec::new();
    let Ok(stream) = mcap::MessageStream::new(&bytes) else {
        return out;
    };
    for m in stream {
        let Ok(m) = m else { break };
        if m.channel.topic == topic {
            out.push(
                serde_json::from_slice(&m.data)
                    .unwrap_or_else(|e| panic!("{}: {topic} is not JSON: {e}", path.display())),
            );
        }
    }
    out
}
