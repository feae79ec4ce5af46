//! `dexrig bench latency`: the whole pipeline as real processes (N capture processes and the
//! daemon, recording on), per-stage latency from capture, dropped and partial frame sets,
//! and CPU per process.
//!
//! On a 2-core machine, eight live sim renderers would compete with the daemon for the CPU,
//! so the capture processes publish frames pre-rendered at start (`--prerender`) at the real
//! frame rate: this measures the pipeline, not the renderer (`source` in the JSON says so).
//! The "capture" instant of a simulated frame is its slot time; publishing into shared memory
//! follows within the copy of the frame (not measured separately: the header carries one
//! capture stamp), so the first stage is capture → received.

use std::collections::BTreeMap;
use std::time::Duration;

use dexrig_track::stats::Quantiles;

use crate::launch::{RigRun, RigSpec};

/// Settings.
#[derive(Debug, Clone)]
pub struct LatencyOptions {
    /// Cameras (1–8).
    pub cameras: usize,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Measured seconds (after every camera is ready).
    pub seconds: f64,
    /// Render live instead of pre-rendered frames.
    pub live: bool,
    /// Busy threads run beside the rig for its whole length (stand-ins for a viewer or a
    /// copy job on the rig computer).
    pub load: usize,
}

/// `n` threads that spin until dropped.
pub(crate) struct BusyLoad {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl BusyLoad {
    /// Starts `n` spinning threads.
    pub(crate) fn start(n: usize) -> anyhow::Result<Self> {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let mut threads = Vec::new();
        for k in 0..n {
            let s = std::sync::Arc::clone(&stop);
            threads.push(std::thread::Builder::new().name(format!("busy{k}")).spawn(
                move || {
                    let mut x = 1u64;
                    while !s.load(std::sync::atomic::Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = std::hint::black_box(
                                x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1),
                            );
                        }
                    }
                },
            )?);
        }
        Ok(Self { stop, threads })
    }
}

impl Drop for BusyLoad {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// CPU use of one process over the run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Cpu {
    /// Process.
    pub name: String,
    /// CPU seconds (user + system) over its life.
    pub cpu_s: f64,
    /// Of one core, over the measured seconds (%).
    pub percent: f64,
}

/// The result (JSON keys are the interface).
#[derive(Debug, Clone, serde::Serialize)]
pub struct LatencyReport {
    /// Capture → pose published (ms).
    pub e2e_ms: Quantiles,
    /// The joint hand + object solve per set (ms).
    pub fit_ms: Quantiles,
    /// Merge + downsample per set in the tracker thread (ms).
    pub fusion_ms: Quantiles,
    /// All tracker work per set before publishing (ms).
    pub tracker_ms: Quantiles,
    /// Stage → latency from capture (ms), in pipeline order.
    pub stages: BTreeMap<String, Quantiles>,
    /// Stage order.
    pub stage_order: Vec<String>,
    /// Frame sets dropped (the tracker was busy and a newer set replaced it).
    pub framesets_dropped: u64,
    /// Frame sets without every camera.
    pub framesets_partial: u64,
    /// Frame sets.
    pub framesets: u64,
    /// Frame sets fitted.
    pub frames: u64,
    /// Measured seconds.
    pub seconds: f64,
    /// Cameras.
    pub cameras: usize,
    /// Frame rate (Hz).
    pub fps: f64,
    /// `sim-prerendered` or `sim-live`.
    pub source: String,
    /// Median fused points per set.
    pub points_p50: f64,
    /// Points fitted per set (the control loop's choice): median, min, max.
    pub points: dexrig_track::stats::MedianRange,
    /// Sets fitted with a point budget below `[solver] max_points`.
    pub budget_adapted_sets: u64,
    /// The control loop's bounds `[min_points, max_points]`.
    pub budget_points_range: [usize; 2],
    /// Busy threads run beside the rig (`--load`).
    pub load: usize,
    /// Per process CPU.
    pub cpu: Vec<Cpu>,
    /// Object ADD-S against truth (mm).
    pub object_add_s_mm: dexrig_track::stats::MeanMax,
    /// Hand MPJPE against truth (mm).
    pub hand_mpjpe_mm: dexrig_track::stats::MeanMax,
    /// The goals of the issue, met or not.
    pub goals: BTreeMap<String, bool>,
    /// The stage whose p99 grows the most over the previous one.
    pub slowest_stage: String,
    /// Logical CPUs of this machine.
    pub machine_cpus: usize,
}

/// Runs the benchmark.
///
/// # Errors
/// Missing binaries or a failing process.
pub fn run(o: &LatencyOptions) -> anyhow::Result<LatencyReport> {
    if !(o.seconds.is_finite() && o.seconds > 0.0) {
        anyhow::bail!("--seconds {}: not a positive duration", o.seconds);
    }
    if !(1..=8).contains(&o.cameras) {
        anyhow::bail!("--cameras {}: the sim rig has 1–8 cameras", o.cameras);
    }
    let work = std::env::temp_dir().join(format!("dexrig-bench-latency-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let spec = RigSpec {
        cameras: o.cameras,
        fps: o.fps,
        prerender: !o.live,
        ..RigSpec::sim("lat", work.clone(), Some(work.join("latency.mcap")))?
    };
    let _load = BusyLoad::start(o.load)?;
    let run = RigRun::start(spec, Duration::from_millis(500))?;
    let (dpid, cpids) = run.pids();
    let cpu_of =
        |pid: u32| dexrig_track::stats::process_cpu_seconds(&pid.to_string()).unwrap_or(0.0);
    let start_cpu: Vec<f64> = std::iter::once(dpid)
        .chain(cpids.iter().copied())
        .map(cpu_of)
        .collect();
    let end_ns = run.epoch_ns() + (o.seconds * 1e9) as u64;
    crate::launch::sleep_until_monotonic(end_ns);
    let end_cpu: Vec<f64> = std::iter::once(dpid)
        .chain(cpids.iter().copied())
        .map(cpu_of)
        .collect();
    let s = run.stop()?;
    let _ = std::fs::remove_dir_all(&work);
    let mut cpu = Vec::new();
    for (k, (a, b)) in start_cpu.iter().zip(&end_cpu).enumerate() {
        let name = if k == 0 {
            "dexrig-fitd".to_owned()
        } else {
            format!("dexrig-capture sim{:02}", k - 1)
        };
        cpu.push(Cpu {
            name,
            cpu_s: *b,
            percent: 100.0 * (b - a) / o.seconds,
        });
    }
    let order: Vec<String> = dexrig_track::stats::STAGES
        .iter()
        .map(|s| (*s).to_owned())
        .collect();
    let mut slowest = String::new();
    let mut worst = f64::MIN;
    let mut prev = 0.0;
    for name in &order {
        if let Some(q) = s.stages.get(name) {
            if name != "logged" && q.p99 - prev > worst {
                worst = q.p99 - prev;
                slowest.clone_from(name);
            }
            prev = q.p99;
        }
    }
    // The goals of issue [1/6]: unloaded, 0 sets dropped and e2e p99 ≤ 33 ms; with load,
    // 0 dropped and p99 ≤ 50 ms (the accuracy ratio to the unloaded run is computed by
    // scripts/bench_latency.py, which runs both side by side).
    let mut goals = BTreeMap::new();
    goals.insert("zero_framesets_dropped".into(), s.framesets_dropped == 0);
    if o.load == 0 {
        goals.insert("e2e_p99_le_33ms".into(), s.e2e_ms.p99 <= 33.0);
    } else {
        goals.insert("e2e_p99_le_50ms".into(), s.e2e_ms.p99 <= 50.0);
    }
    Ok(LatencyReport {
        e2e_ms: s.e2e_ms,
        fit_ms: s.fit_ms,
        fusion_ms: s.fusion_ms,
        tracker_ms: s.tracker_ms,
        stages: s.stages,
        stage_order: order,
        framesets_dropped: s.framesets_dropped,
        framesets_partial: s.framesets_partial,
        framesets: s.framesets,
        frames: s.frames,
        seconds: o.seconds,
        cameras: o.cameras,
        fps: o.fps,
        source: if o.live {
            "sim-live"
        } else {
            "sim-prerendered"
        }
        .into(),
        points_p50: s.points_p50,
        points: s.points,
        budget_adapted_sets: s.budget_adapted_sets,
        budget_points_range: s.budget_points_range,
        load: o.load,
        cpu,
        object_add_s_mm: s.object_add_s_mm,
        hand_mpjpe_mm: s.hand_mpjpe_mm,
        goals,
        slowest_stage: slowest,
        machine_cpus: std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
    })
}

/// Prints the report for people.
pub fn print(r: &LatencyReport) {
    println!(
        "pipeline latency: {} cameras × {} fps, {:.0} s, frames {}, {} busy threads beside; {} sets, {} fitted, {} partial, {} dropped",
        r.cameras, r.fps, r.seconds, r.source, r.load, r.framesets, r.frames, r.framesets_partial, r.framesets_dropped
    );
    println!(
        "  points per set           p50 {:.0}, min {:.0}, max {:.0} (bounds {}–{}); {} sets below max_points",
        r.points.p50,
        r.points.min,
        r.points.max,
        r.budget_points_range[0],
        r.budget_points_range[1],
        r.budget_adapted_sets
    );
    println!("  stage (from capture)      p50      p90      p99      max   ms");
    for name in &r.stage_order {
        if let Some(q) = r.stages.get(name) {
            println!(
                "  {name:22} {:8.2} {:8.2} {:8.2} {:8.2}",
                q.p50, q.p90, q.p99, q.max
            );
        }
    }
    for (label, q) in [
        ("fit (joint solve)", r.fit_ms),
        ("fusion (merge+voxel)", r.fusion_ms),
        ("tracker, all", r.tracker_ms),
    ] {
        println!(
            "  {label:22} {:8.2} {:8.2} {:8.2} {:8.2}",
            q.p50, q.p90, q.p99, q.max
        );
    }
    for c in &r.cpu {
        println!("  cpu {:24} {:6.1} % of a core", c.name, c.percent);
    }
    for (g, ok) in &r.goals {
        println!("  goal {g:26} {}", if *ok { "met" } else { "MISSED" });
    }
    println!("  slowest stage: {}", r.slowest_stage);
}

/// The arguments of `dexrig bench latency`.
#[derive(clap::Args, Debug)]
pub struct LatencyArgs {
    /// Camera processes (1–8).
    #[arg(long, default_value_t = 8, value_parser = crate::flag::sim_cameras)]
    pub cameras: usize,
    /// Frames per second (Hz, 0.1–1000).
    #[arg(long, default_value_t = 30.0, value_parser = crate::flag::fps)]
    pub fps: f64,
    /// Measured seconds (after every camera is ready), above 0, at most 86400.
    #[arg(long, default_value_t = 60.0, value_parser = crate::flag::seconds)]
    pub seconds: f64,
    /// Render live instead of publishing pre-rendered frames.
    #[arg(long)]
    pub live: bool,
    /// Run N busy threads beside the rig for its whole length (the other work of a rig
    /// computer: a viewer, a copy job), 0–64. The JSON records it as `load`.
    #[arg(long, default_value_t = 0, value_parser = crate::flag::load)]
    pub load: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig bench latency` ([`run`]) and prints its report.
///
/// # Errors
/// A `--load` over 64, or as [`run`].
pub fn command(a: LatencyArgs) -> anyhow::Result<std::process::ExitCode> {
    let load = a.load;
    if load > 64 {
        anyhow::bail!("--load {load}: use 0 to 64 busy threads");
    }
    let r = run(&LatencyOptions {
        cameras: a.cameras,
        fps: a.fps,
        seconds: a.seconds,
        live: a.live,
        load,
    })?;
    crate::cmd::report(&r, a.json, print)?;
    Ok(std::process::ExitCode::SUCCESS)
}
