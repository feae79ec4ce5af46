//! `dexrig demo` (offline rigid tracking): a generated object moves along a trajectory over a
//! table, 8 simulated D415-like cameras render it to depth (with noise), the fused cloud is
//! tracked frame to frame, and the error against the known trajectory is printed.
//!
//! This is the single-process demo; the multi-process capture → daemon demo replaces it later.

use std::time::Instant;

use serde::Serialize;

use dexrig_fit::follow::{FollowOptions, RigidFollower};
use dexrig_fit::grid::SdfGrid;
use dexrig_fit::math::{rotation_angle_between, translation_distance};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::metrics::add_s;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::synth::{demo_trajectory, SimRig};

use crate::bench::{median, Quantiles};

/// Demo settings.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Built-in object name (`box`, `cylinder`, `sphere`).
    pub object: String,
    /// Frames (at 30 fps, 300 = 10 s).
    pub frames: usize,
    /// Noise seed.
    pub seed: u64,
    /// Apply D415-like noise.
    pub noise: bool,
    /// Fit on a precomputed distance grid of this spacing (m), finishing with exact BVH
    /// iterations (DART's scheme); `None` fits on the exact mesh throughout.
    pub grid_voxel_m: Option<f64>,
}

/// Mean and max of a per-frame figure.
#[derive(Debug, Serialize, Clone, Copy)]
pub struct MeanMax {
    /// Mean over frames.
    pub mean: f64,
    /// Worst frame.
    pub max: f64,
}

/// What the demo prints.
#[derive(Debug, Serialize)]
pub struct DemoSummary {
    /// Frames tracked.
    pub frames: usize,
    /// Cameras rendered per frame.
    pub cameras: usize,
    /// Object tracked.
    pub object: String,
    /// Whether noise was on.
    pub noise: bool,
    /// Distance-grid spacing (m) used for the early iterations, or null (exact throughout).
    pub grid_voxel_m: Option<f64>,
    /// Fused points per frame (p50).
    pub points_p50: f64,
    /// ADD-S against the true trajectory (mm).
    pub object_add_s_mm: MeanMax,
    /// Translation error (mm).
    pub translation_error_mm: MeanMax,
    /// Rotation error (deg).
    pub rotation_error_deg: MeanMax,
    /// Frames flagged as lost.
    pub frames_lost: usize,
    /// LM closest-point passes per frame.
    pub iterations: Quantiles,
    /// Fit time per frame (ms, this machine).
    pub fit_ms: Quantiles,
    /// Render + fusion time per frame (ms).
    pub sim_ms: Quantiles,
}

fn mean_max(xs: &[f64]) -> MeanMax {
    MeanMax {
        mean: xs.iter().sum::<f64>() / xs.len().max(1) as f64,
        max: xs.iter().copied().fold(0.0, f64::max),
    }
}

/// Runs the demo.
///
/// # Errors
/// An unknown object name.
pub fn run(opts: &DemoOptions) -> anyhow::Result<DemoSummary> {
    let mesh = builtin(&opts.object).ok_or_else(|| {
        anyhow::anyhow!(
            "unknown object '{}': choose one of {}",
            opts.object,
            dexrig_fit::mesh::shapes::BUILTIN_OBJECTS
                .map(|o| o.0)
                .join(", ")
        )
    })?;
    let sdf = MeshSdf::new(&mesh, &opts.object)?;
    let grid = opts
        .grid_voxel_m
        .map(|v| SdfGrid::new(&sdf, &opts.object, v, 0.02))
        .transpose()?;
    let mut rig = SimRig::dexycb_like(opts.seed);
    if !opts.noise {
        rig.noise = None;
    }
    let n = opts.frames.max(1);
    let mut tracker = RigidFollower::new(demo_trajectory(0, n), FollowOptions::default());
    let (mut adds, mut te, mut re, mut its, mut fit, mut sim, mut npts) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut lost = 0;
    for k in 0..n {
        let truth = demo_trajectory(k, n);
        let t0 = Instant::now();
        let pts = rig.observe(&[(&mesh, truth)]);
        let t1 = Instant::now();
        let (pose, q) = tracker.update_with(&sdf, grid.as_ref(), &pts);
        let t2 = Instant::now();
        sim.push((t1 - t0).as_secs_f64() * 1e3);
        fit.push((t2 - t1).as_secs_f64() * 1e3);
        npts.push(pts.len() as f64);
        its.push(q.iterations as f64);
        if q.lost {
            lost += 1;
        }
        adds.push(add_s(&sdf, &pose, &truth) * 1e3);
        te.push(translation_distance(&pose, &truth) * 1e3);
        re.push(rotation_angle_between(&pose, &truth).to_degrees());
    }
    Ok(DemoSummary {
        frames: n,
        cameras: rig.cameras.len(),
        object: opts.object.clone(),
        noise: opts.noise,
        grid_voxel_m: opts.grid_voxel_m,
        points_p50: median(&npts),
        object_add_s_mm: mean_max(&adds),
        translation_error_mm: mean_max(&te),
        rotation_error_deg: mean_max(&re),
        frames_lost: lost,
        iterations: Quantiles::of(&its),
        fit_ms: Quantiles::of(&fit),
        sim_ms: Quantiles::of(&sim),
    })
}

/// The human-readable summary.
pub fn print_summary(s: &DemoSummary) {
    println!("dexrig demo: offline rigid tracking of '{}' over {} frames, {} simulated cameras (640x480, noise {})", s.object, s.frames, s.cameras, if s.noise { "D415-like" } else { "off" });
    match s.grid_voxel_m {
        Some(v) => println!("  fit                      distance grid ({:.1} mm) for early iterations, exact BVH for the last", v * 1e3),
        None => println!("  fit                      exact BVH closest points throughout"),
    }
    println!("  fused points per frame   p50 {:.0}", s.points_p50);
    println!(
        "  ADD-S vs truth           mean {:.3} mm, max {:.3} mm",
        s.object_add_s_mm.mean, s.object_add_s_mm.max
    );
    println!(
        "  translation error        mean {:.3} mm, max {:.3} mm",
        s.translation_error_mm.mean, s.translation_error_mm.max
    );
    println!(
        "  rotation error           mean {:.3} deg, max {:.3} deg",
        s.rotation_error_deg.mean, s.rotation_error_deg.max
    );
    println!("  frames lost              {}", s.frames_lost);
    println!(
        "  LM passes per frame      p50 {:.0}, p99 {:.0}",
        s.iterations.p50, s.iterations.p99
    );
    println!(
        "  fit time per frame       p50 {:.2} ms, p99 {:.2} ms (this machine)",
        s.fit_ms.p50, s.fit_ms.p99
    );
    println!(
        "  render+fusion per frame  p50 {:.2} ms, p99 {:.2} ms",
        s.sim_ms.p50, s.sim_ms.p99
    );
}
