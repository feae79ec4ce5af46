//! `dexrig-capture`: one depth camera's capture process. See `dexrig-capture --help`.

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::{Parser, ValueEnum};

use dexrig_capture::sim::SimSource;
use dexrig_capture::{run, CaptureOptions};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SourceKind {
    /// Simulated D415 of the built-in 8-camera rig, scripted grasp.
    Sim,
}

/// dexrig-capture: publishes one depth camera's frames over iceoryx2 shared memory, on the
/// service `[<rig>/]dexrig/cam/<serial>/depth` (plus an event service of the same name).
///
/// Run one process per camera. SIGINT or SIGTERM stops it cleanly; counters (published,
/// late, dropped) are logged to stderr every few seconds.
///
/// Example (the simulated rig, camera 3 of 8):
///   dexrig-capture --source sim --camera 3
#[derive(Parser, Debug)]
#[command(name = "dexrig-capture", version, about, long_about)]
struct Args {
    /// Frame source.
    #[arg(long, value_enum, default_value = "sim")]
    source: SourceKind,
    /// Camera index in the rig (sim: 0–7; its serial is sim00 … sim07).
    #[arg(long, default_value_t = 0)]
    camera: u32,
    /// Rig id prefixed to every service name, so two rigs (or tests) can share a host.
    #[arg(long, default_value = "")]
    rig: String,
    /// Frames per second.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Stop after this many frames (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    frames: Option<u64>,
    /// Exact depth instead of D415-like noise (sim).
    #[arg(long)]
    no_noise: bool,
    /// Noise seed (sim).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also publish ground truth (hand parameters, keypoints, object poses) on
    /// `[<rig>/]dexrig/sim/truth` (sim; run it on one camera of the rig).
    #[arg(long)]
    publish_truth: bool,
    /// Slot clock epoch (CLOCK_MONOTONIC ns). Slot k is due at epoch + k/fps; processes given
    /// the same epoch share slots (the demo passes one epoch to all 8 cameras so the scripted
    /// grasp starts at slot 0). Default 0: slots on the clock's own origin.
    #[arg(long, default_value_t = 0)]
    epoch_ns: u64,
    /// Render the sim's 10 s grasp loop once at start (a few seconds), then publish it from
    /// memory: eight live sim cameras need about all of a 2-core machine.
    #[arg(long)]
    prerender: bool,
    /// Wait, once the source is ready (pre-rendered), for this file to hold the slot clock
    /// epoch (CLOCK_MONOTONIC ns, decimal), and use it instead of --epoch-ns. A launcher
    /// writes it once every camera says it is ready, so all start on the same slot.
    #[arg(long)]
    epoch_file: Option<std::path::PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("error: cannot install the SIGINT/SIGTERM handler: {e}");
        return ExitCode::from(2);
    }
    let mut source: Box<dyn dexrig_capture::Source> = match args.source {
        SourceKind::Sim => {
            match SimSource::new(args.camera as usize, args.fps, !args.no_noise, args.seed) {
                Ok(s) if args.prerender => {
                    match dexrig_capture::prerender::Prerendered::new(
                        s,
                        dexrig_fit::grasp::GRASP_FRAMES,
                    ) {
                        Ok(p) => Box::new(p),
                        Err(e) => {
                            eprintln!("error: {e}");
                            return ExitCode::from(2);
                        }
                    }
                }
                Ok(s) => Box::new(s),
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            }
        }
    };
    let mut epoch_ns = args.epoch_ns;
    if let Some(f) = &args.epoch_file {
        eprintln!(
            "dexrig-capture camera {}: ready, waiting for the epoch in {}",
            args.camera,
            f.display()
        );
        loop {
            if stop.load(Ordering::Relaxed) {
                return ExitCode::SUCCESS;
            }
            if let Ok(text) = std::fs::read_to_string(f) {
                match text.trim().parse::<u64>() {
                    Ok(e) => {
                        epoch_ns = e;
                        break;
                    }
                    Err(e) if text.ends_with('\n') => {
                        eprintln!("error: {}: '{}' is not an epoch in ns: {e}", f.display(), text.trim());
                        return ExitCode::from(2);
                    }
                    Err(_) => {}
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let opts = CaptureOptions {
        rig: args.rig,
        camera_index: args.camera,
        max_frames: args.frames,
        log_every: Duration::from_secs(5),
        publish_truth: args.publish_truth,
        epoch_ns,
    };
    match run(source.as_mut(), &opts, &stop) {
        Ok(c) => {
            eprintln!(
                "dexrig-capture: stopped; published {} late {} dropped {}",
                c.published, c.late, c.dropped
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
