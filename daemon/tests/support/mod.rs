//! Fixtures shared by the daemon's tests and examples: frame sets of the sim rig rendered
//! in-process (as ingest would hand them to the tracker) and the sim rig's configuration.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use dexrig_capture::sim::SimSource;
use dexrig_capture::Source;
use dexrig_fitd::pipeline::{Frame, Set};
use dexrig_ipc_schema::{FrameHeader, TruthMessage};
use dexrig_track::assembler::{Arrival, FrameSet};
use dexrig_track::fusion::Fusion;

/// Set `slot` of the 8 sim cameras, each frame back-projected as ingest does, and its truth.
pub fn sim_set(cams: &mut [SimSource], fusion: &Fusion, slot: u64) -> (Set, TruthMessage) {
    let mut frames = Vec::new();
    let mut truth = None;
    for (i, cam) in cams.iter_mut().enumerate() {
        let info = cam.info();
        let mut depth = vec![0u16; (info.width * info.height) as usize];
        let meta = cam.next_frame(slot, &mut depth).unwrap();
        if i == 0 {
            truth = Some(Source::truth(cam, slot).unwrap());
        }
        let mut header = FrameHeader::new(&info.serial, i as u32, info.width, info.height);
        header.device_frame_counter = meta.device_frame_counter;
        header.depth_unit_m = 0.001;
        let mut points = Vec::new();
        fusion.project(i, &depth, 0.001, &mut points);
        frames.push(Some(Arrival {
            camera: i,
            capture_ns: slot * 33_333_333,
            receive_ns: slot * 33_333_333,
            frame: Frame {
                header,
                depth,
                points,
            },
        }));
    }
    let set = FrameSet {
        sequence: slot,
        frames,
        present: 0xff,
        capture_ns: slot * 33_333_333,
        complete_ns: slot * 33_333_333,
    };
    (set, truth.unwrap())
}

/// The 8-camera sim rig, the can, the right default hand (shape fixed), `threads` solver
/// threads, no recording.
pub fn sim_config(threads: usize) -> dexrig_track::config::Resolved {
    let text = format!(
        "[cameras]\nsim = 8\nfps = 30\n\n[[object]]\nname = \"can\"\nbuiltin = \"cylinder\"\n\n\
         [hand]\nside = \"right\"\nestimate_shape = false\n\n[solver]\nthreads = {threads}\n\n\
         [logging]\nenabled = false\n"
    );
    dexrig_track::config::parse(&text, "tracker_loop", std::path::Path::new(".")).unwrap()
}

/// A fresh scratch folder `dexrig-<tag>-<pid>` for a daemon process under test, with its
/// configuration `fitd.toml`: `cameras` sim cameras on rig `<tag><pid>`, recording off.
/// Returns (folder, rig id, configuration path).
pub fn sim_daemon_dir(
    tag: &str,
    cameras: usize,
) -> (std::path::PathBuf, String, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("dexrig-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let rig = format!("{tag}{}", std::process::id());
    let cfg = dir.join("fitd.toml");
    std::fs::write(
        &cfg,
        format!(
            "[services]\nrig = \"{rig}\"\n[cameras]\nsim = {cameras}\n[logging]\nenabled = false\n"
        ),
    )
    .unwrap();
    (dir, rig, cfg)
}
