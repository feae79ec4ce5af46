//! `dexrig-fitd`: the fitting daemon. See `dexrig-fitd --help`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::Parser;

use dexrig_fitd::pipeline::PipelineFlags;
use dexrig_fitd::{run, RunOptions};
use dexrig_track::config;

/// dexrig-fitd: the fitting daemon of a dexrig capture rig.
///
/// Subscribes to every camera of the configuration over iceoryx2 shared memory
/// (`[<rig>/]dexrig/cam/<serial>/depth`), groups frames into sets by capture time, fuses them
/// into one world-frame cloud, tracks the hand and the objects, publishes the poses on
/// `[<rig>/]dexrig/fit/poses` and records everything to MCAP (open it in Foxglove).
///
/// Under systemd it sends READY once its services are open, WATCHDOG pings, and a STATUS line
/// (sets/s, latency, cameras present). SIGINT or SIGTERM stops it and finalises the recording.
///
/// Examples:
///   dexrig-fitd --config /etc/dexrig/fitd.toml
///   dexrig-fitd --config sim.toml --init-from-truth --seconds 10 --summary-json run.json
#[derive(Parser, Debug)]
#[command(name = "dexrig-fitd", version, about, long_about)]
struct Args {
    /// The daemon configuration (TOML; see the README and track/src/config.rs).
    #[arg(long)]
    config: PathBuf,
    /// Start (and restart after loss) the hand and objects from the simulated truth service
    /// (`[<rig>/]dexrig/sim/truth`). For benchmarks and the demo.
    #[arg(long)]
    init_from_truth: bool,
    /// Subscribe to the simulated truth service and record it as `/truth/poses`, never fitting
    /// from it (the tracker finds everything from depth), so `dexrig eval` can score the
    /// recording. `dexrig demo` passes it.
    #[arg(long)]
    record_truth: bool,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
    /// Write the run summary (counters, latencies, accuracy, MCAP paths) here at exit. Checked
    /// at start-up by the output rule of `dexrig-files`: a device, FIFO or folder, or the
    /// configuration itself, is refused; an existing regular file is replaced (a restarted
    /// daemon writes its summary again), through a temporary file renamed at exit.
    #[arg(long)]
    summary_json: Option<PathBuf>,
    /// Override the rig id (service prefix) of the configuration.
    #[arg(long)]
    rig: Option<String>,
    /// Override the recording folder of the configuration.
    #[arg(long)]
    log_dir: Option<PathBuf>,
    /// Override the recording's file name.
    #[arg(long)]
    log_file: Option<String>,
    /// Do not record.
    #[arg(long)]
    no_log: bool,
    /// Stop (as on SIGTERM: the recording is finalised) once process PID is no longer this
    /// daemon's parent, i.e. the launcher exited or was killed, even by SIGKILL. Checked every
    /// 0.2 s. For launchers such as `dexrig demo`; systemd needs none.
    #[arg(long, value_name = "PID")]
    parent_pid: Option<u32>,
    /// Test only (hidden): wedge the main loop after this many sets, for the watchdog test.
    #[arg(long, hide = true)]
    test_stall_after_sets: Option<u64>,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let args = Args::parse();
    match real_main(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // Once (not also through tracing: both went to stderr, so errors printed twice).
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Most `--seconds` (a year): a longer run is "until SIGTERM" (leave the flag out).
const MAX_SECONDS: f64 = 365.0 * 86_400.0;

/// `--seconds`: positive and at most [`MAX_SECONDS`].
fn seconds_flag(s: f64) -> anyhow::Result<Duration> {
    if !(s.is_finite() && s > 0.0 && s <= MAX_SECONDS) {
        anyhow::bail!(
            "--seconds {s}: use a positive duration of at most {MAX_SECONDS} s (leave it out to run until SIGTERM)"
        );
    }
    Duration::try_from_secs_f64(s).map_err(|e| anyhow::anyhow!("--seconds {s}: {e}"))
}

fn real_main(args: &Args) -> anyhow::Result<()> {
    let mut cfg = config::load(&args.config)?;
    let summary_rule = dexrig_files::write::OutputRule {
        force: true,
        inputs: &[args.config.as_path()],
        what: "--summary-json",
    };
    if let Some(p) = &args.summary_json {
        dexrig_files::check_output(p, &summary_rule)?;
    }
    if let Some(r) = &args.rig {
        cfg.rig.clone_from(r);
    }
    if let Some(d) = &args.log_dir {
        cfg.logging.dir.clone_from(d);
    }
    if let Some(f) = &args.log_file {
        cfg.logging.file = Some(f.clone());
    }
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .map_err(|e| anyhow::anyhow!("cannot install the SIGINT/SIGTERM handler: {e}"))?;
    let duration = args.seconds.map(seconds_flag).transpose()?;
    if let Some(pid) = args.parent_pid {
        dexrig_ipc_schema::lifecycle::watch_parent(pid, Arc::clone(&stop))?;
    }
    let summary = run(
        &cfg,
        &RunOptions {
            flags: PipelineFlags {
                init_from_truth: args.init_from_truth,
                record_truth: args.record_truth,
            },
            duration,
            no_log: args.no_log,
            test_stall_after_sets: args.test_stall_after_sets,
        },
        &stop,
    )?;
    tracing::info!(
        "dexrig-fitd: stopped after {:.1} s; {} sets fitted, {} partial, {} dropped; e2e p50 {:.1} ms p99 {:.1} ms; recording {}",
        summary.seconds,
        summary.frames,
        summary.framesets_partial,
        summary.framesets_dropped,
        summary.e2e_ms.p50,
        summary.e2e_ms.p99,
        if summary.mcap_path.is_empty() { "off" } else { &summary.mcap_path }
    );
    if let Some(p) = &args.summary_json {
        let text = serde_json::to_string_pretty(&summary)?;
        let mut out = dexrig_files::OutputFile::create(p, &summary_rule)?;
        std::io::Write::write_all(&mut out, text.as_bytes())
            .map_err(|e| anyhow::anyhow!("{}: cannot write --summary-json: {e}", p.display()))?;
        out.commit()?;
    }
    Ok(())
}
