#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Permissions and who can talk to whom, checked on a running rig (8 sim cameras started
//! before the daemon, which must converge: all 8 cameras seen, poses published):
//!
//! - the recording is created 0640 (never readable or writable by others);
//! - the iceoryx2 shared-memory segments the rig's processes map (`/proc/<pid>/maps`) are not
//!   readable or writable by others, except iceoryx2's per-host `*.global_mgmt` segment, which
//!   iceoryx2 0.10 always creates 0666 (`enable_global_access(true)`; documented upstream
//!   exception, not configurable without patching it);
//! - none of the rig's processes holds a TCP or UDP socket (`/proc/net/{tcp,tcp6,udp,udp6}`
//!   inodes against the `socket:[inode]` links of `/proc/<pid>/fd`).

use std::collections::BTreeSet;
use std::os::unix::fs::PermissionsExt;
use std::time::Duration;

use dexrig::launch::{RigRun, RigSpec};

/// The socket inodes process `pid` holds.
fn socket_inodes(pid: u32) -> BTreeSet<u64> {
    let mut out = BTreeSet::new();
    let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/fd")) else {
        return out;
    };
    for e in dir.flatten() {
        if let Ok(t) = std::fs::read_link(e.path()) {
            let t = t.to_string_lossy().into_owned();
            if let Some(n) = t.strip_prefix("socket:[").and_then(|r| r.strip_suffix(']')) {
                if let Ok(n) = n.parse() {
                    out.insert(n);
                }
            }
        }
    }
    out
}

/// Inode → "table local-address state" of every TCP/UDP socket on the host.
fn inet_sockets() -> Vec<(u64, String)> {
    let mut out = Vec::new();
    for table in ["tcp", "tcp6", "udp", "udp6"] {
        let text = std::fs::read_to_string(format!("/proc/net/{table}")).unwrap();
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if let (Some(local), Some(state), Some(inode)) = (f.get(1), f.get(3), f.get(9)) {
                if let Ok(i) = inode.parse() {
                    out.push((i, format!("{table} {local} state {state}")));
                }
            }
        }
    }
    out
}

/// The `/dev/shm` files process `pid` maps.
fn shm_segments(pid: u32) -> BTreeSet<String> {
    std::fs::read_to_string(format!("/proc/{pid}/maps"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .filter(|p| p.starts_with("/dev/shm/"))
        .map(str::to_owned)
        .collect()
}

#[test]
fn recordings_and_segments_are_not_world_accessible_and_nothing_listens_on_the_network() {
    let work = std::env::temp_dir().join(format!("dexrig-perm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let mcap = work.join("perm.mcap");
    let spec = RigSpec::sim("perm", work.clone(), Some(mcap.clone())).unwrap();
    // The cameras first, the daemon after them: they converge.
    let mut run = RigRun::start_cameras_first(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let all = (1u64 << 8) - 1;
    let mut n = 0;
    run.wait_for_poses(
        &mut watch,
        "30 sets with all 8 cameras",
        Duration::from_secs(240),
        |p| {
            n += u32::from(p.cameras_present == all);
            n >= 30
        },
    )
    .unwrap();
    let (daemon, cams) = run.pids();
    let pids: Vec<u32> = std::iter::once(daemon).chain(cams).collect();
    assert!(pids.iter().all(|p| *p > 0), "{pids:?}");

    // The recording.
    let mode = std::fs::metadata(&mcap).unwrap().permissions().mode() & 0o777;
    eprintln!("recording {}: {mode:o}", mcap.display());
    assert_eq!(
        mode & !0o640,
        0,
        "recording mode {mode:o}, want at most 0640"
    );

    // The shared-memory segments the rig's processes map.
    let mut segments = BTreeSet::new();
    for p in &pids {
        segments.extend(shm_segments(*p));
    }
    assert!(
        segments.len() > 8,
        "the rig maps only {segments:?}: not found through /proc/<pid>/maps"
    );
    let mut modes = std::collections::BTreeMap::<String, usize>::new();
    let mut open_to_others = Vec::new();
    for s in &segments {
        let Ok(m) = std::fs::metadata(s) else {
            continue;
        };
        let mode = m.permissions().mode() & 0o777;
        *modes.entry(format!("{mode:o}")).or_default() += 1;
        if mode & 0o007 != 0 && !s.ends_with(".global_mgmt") {
            open_to_others.push(format!("{s} {mode:o}"));
        }
        if s.ends_with(".global_mgmt") {
            eprintln!("upstream exception: {s} {mode:o}");
        }
    }
    eprintln!(
        "{} shared-memory segments mapped by the rig, by mode: {modes:?}",
        segments.len()
    );
    assert!(
        open_to_others.is_empty(),
        "segments open to other users: {open_to_others:?}"
    );
    // Not mapped for long by anyone, so not in the maps: iceoryx2's per-host management
    // segment, printed for the record (0666 in iceoryx2 0.10, see the module doc).
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("iox2_") && name.ends_with(".global_mgmt") {
            let mode = e.metadata().unwrap().permissions().mode() & 0o777;
            eprintln!("upstream exception: /dev/shm/{name} {mode:o}");
        }
    }

    // The network: no TCP/UDP socket held by any process of the rig.
    let inet = inet_sockets();
    let mut unix_or_other = 0;
    for p in &pids {
        let held = socket_inodes(*p);
        let bad: Vec<&String> = inet
            .iter()
            .filter(|(i, _)| held.contains(i))
            .map(|(_, d)| d)
            .collect();
        assert!(bad.is_empty(), "process {p} holds network sockets: {bad:?}");
        unix_or_other += held.len();
    }
    eprintln!(
        "{} processes, {unix_or_other} sockets (all non-inet), {} inet sockets on the host",
        pids.len(),
        inet.len()
    );

    let s = run.stop().unwrap();
    assert_eq!(s.cameras_seen, 8);
    assert!(s.frames >= 30);
    let _ = std::fs::remove_dir_all(&work);
}
