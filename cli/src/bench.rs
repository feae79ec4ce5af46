//! `dexrig bench …`: closest-point throughput (`sdf`), solver convergence (`solve`), and the
//! point-file generator the benchmark script uses (`points`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use serde::Serialize;

use dexrig_fit::energy::{e_depth_and_gradient, EnergyOptions, Loss};
use dexrig_fit::grid::SdfGrid;
use dexrig_fit::math::{rotation_angle_between, translation_distance, Pose, Vec3};
use dexrig_fit::mesh::Mesh;
use dexrig_fit::metrics::add_s;
use dexrig_fit::rng::Rng;
use dexrig_fit::sdf::MeshSdf;
use dexrig_fit::solver::{
    linearize, solve_gradient_descent, solve_lm_schedule, GdOptions, LmOptions,
};
use dexrig_sim::synth::SimRig;

use crate::cmd::{load_any_mesh, output, remove_outputs_on_stop, report};
use crate::{flag, points_io};

pub use dexrig_ipc_schema::stats::{median, percentile, Quantiles};

/// Result of `dexrig bench sdf`.
#[derive(Debug, Serialize)]
pub struct SdfBench {
    /// Closest point + gradient queries per second (median pass).
    pub queries_per_s: f64,
    /// BVH build time (ms, median of 5 builds).
    pub build_ms: f64,
    /// Rayon threads.
    pub threads: usize,
    /// Points per pass.
    pub points: usize,
    /// Mesh triangles.
    pub triangles: usize,
    /// Association gate (m), or null for exact (ungated) queries.
    pub max_dist_m: Option<f64>,
    /// Timed passes.
    pub passes: usize,
    /// Median pass time (ms).
    pub pass_ms_p50: f64,
    /// Fraction of points within the gate (1 when ungated).
    pub associated: f64,
    /// E_depth of the points at the identity pose (m²), a checksum across runs.
    pub energy_m2: f64,
    /// Exact queries with a warm start: each point's closest triangle from the previous pass
    /// bounds its search (temporal coherence across solver iterations). Same answers.
    pub warm_queries_per_s: f64,
    /// The precomputed distance grid, when `--grid` was given.
    pub grid: Option<GridBench>,
}

/// The distance-grid part of `dexrig bench sdf`.
#[derive(Debug, Serialize)]
pub struct GridBench {
    /// Node spacing (m).
    pub voxel_m: f64,
    /// Padding around the mesh bounds (m).
    pub padding_m: f64,
    /// Build time (ms, one build, `threads` threads).
    pub build_ms: f64,
    /// Memory of the values (MB).
    pub memory_mb: f64,
    /// Lookups + gradient per second (median pass).
    pub queries_per_s: f64,
    /// RMS |grid − exact| distance over the points (m).
    pub rms_error_m: f64,
    /// Max |grid − exact| distance over the points (m).
    pub max_error_m: f64,
}

/// Times closest-point + gradient passes (E_depth and its SE(3) gradient over all points) in
/// a pool of `threads` threads.
pub fn bench_sdf(
    mesh: &Mesh,
    points: &[Vec3],
    threads: usize,
    max_dist: Option<f64>,
    passes: usize,
    grid_voxel: Option<f64>,
) -> anyhow::Result<SdfBench> {
    let mut builds = Vec::new();
    let mut sdf = None;
    for _ in 0..5 {
        let t = Instant::now();
        let s = MeshSdf::new(mesh, "bench")?;
        builds.push(t.elapsed().as_secs_f64() * 1e3);
        sdf = Some(s);
    }
    let sdf = sdf.ok_or_else(|| anyhow::anyhow!("no BVH built"))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()?;
    let opts = EnergyOptions {
        gate: max_dist,
        loss: Loss::L2,
    };
    let pose = Pose::identity();
    let (times, eg) = pool.install(|| {
        let eg = e_depth_and_gradient(&sdf, &pose, points, &opts); // warm-up
        let times: Vec<f64> = (0..passes.max(1))
            .map(|_| {
                let t = Instant::now();
                let r = e_depth_and_gradient(&sdf, &pose, points, &opts);
                std::hint::black_box(r);
                t.elapsed().as_secs_f64()
            })
            .collect();
        (times, eg)
    });
    let p50 = median(&times);
    let time_passes = |f: &(dyn Fn() + Sync)| {
        pool.install(|| {
            f();
            let ts: Vec<f64> = (0..passes.max(1))
                .map(|_| {
                    let t = Instant::now();
                    f();
                    t.elapsed().as_secs_f64()
                })
                .collect();
            median(&ts)
        })
    };
    let hints = std::sync::Mutex::new(Vec::new());
    let warm = time_passes(&|| {
        if let Ok(mut h) = hints.lock() {
            std::hint::black_box(linearize(&sdf, &pose, points, &opts, &mut h));
        }
    });
    let grid = match grid_voxel {
        None => None,
        Some(voxel) => {
            let padding = max_dist.unwrap_or(0.02).max(0.01);
            let t = Instant::now();
            let g = pool.install(|| SdfGrid::new(&sdf, "bench", voxel, padding))?;
            let build_ms = t.elapsed().as_secs_f64() * 1e3;
            let secs = time_passes(&|| {
                std::hint::black_box(linearize(&g, &pose, points, &opts, &mut Vec::new()));
            });
            let (rms, max, _) = g.error_against(&sdf, points);
            Some(GridBench {
                voxel_m: voxel,
                padding_m: padding,
                build_ms,
                memory_mb: g.memory_bytes() as f64 / 1e6,
                queries_per_s: points.len() as f64 / secs,
                rms_error_m: rms,
                max_error_m: max,
            })
        }
    };
    Ok(SdfBench {
        queries_per_s: points.len() as f64 / p50,
        build_ms: median(&builds),
        threads: threads.max(1),
        points: points.len(),
        triangles: sdf.triangle_count(),
        max_dist_m: max_dist,
        passes: passes.max(1),
        pass_ms_p50: p50 * 1e3,
        associated: eg.inliers as f64 / points.len().max(1) as f64,
        energy_m2: eg.energy,
        warm_queries_per_s: points.len() as f64 / warm,
        grid,
    })
}

/// One solver's convergence figures in `dexrig bench solve`.
#[derive(Debug, Serialize)]
pub struct SolverFigures {
    /// Closest-point passes (p50 over trials).
    pub iterations_p50: f64,
    /// Wall time to converge (ms, p50 over trials).
    pub time_ms_p50: f64,
    /// Final translation error (mm, p50).
    pub translation_error_mm_p50: f64,
    /// Final rotation error (deg, p50).
    pub rotation_error_deg_p50: f64,
    /// Final ADD-S (mm, max over trials).
    pub add_s_mm_max: f64,
}

/// Result of `dexrig bench solve`.
#[derive(Debug, Serialize)]
pub struct SolveBench {
    /// Object name.
    pub object: String,
    /// Points per trial (fused from 8 simulated cameras, D415 noise).
    pub points: usize,
    /// Initial error: translation (mm).
    pub init_translation_mm: f64,
    /// Initial error: rotation (deg).
    pub init_rotation_deg: f64,
    /// Trials.
    pub trials: usize,
    /// Levenberg–Marquardt, coarse-to-fine gates 50/20/10 mm.
    pub lm: SolverFigures,
    /// Gradient descent (the paper's first-order method), gate 20 mm then 10 mm.
    pub gradient_descent: SolverFigures,
}

/// Compares LM and gradient descent from the same perturbed starts on the same data.
pub fn bench_solve(
    name: &str,
    mesh: &Mesh,
    trials: usize,
    init_mm: f64,
    init_deg: f64,
    seed: u64,
) -> anyhow::Result<SolveBench> {
    let sdf = MeshSdf::new(mesh, name)?;
    let mut rig = SimRig::dexycb_like(seed);
    let truth = Pose::new(Vec3::new(0.02, -0.03, 0.14), Vec3::new(0.3, -0.2, 0.8));
    let pts = rig.observe(&[(mesh, truth)]);
    let mut rng = Rng::new(seed ^ 0x5eed);
    let mut lm = Vec::new();
    let mut gd = Vec::new();
    for _ in 0..trials.max(1) {
        let init = Pose::new(
            truth.translation.vector + rng.unit_vector() * init_mm / 1e3,
            Vec3::zeros(),
        ) * Pose::rotation(rng.unit_vector() * init_deg.to_radians())
            * Pose::from_parts(Default::default(), truth.rotation);
        let t = Instant::now();
        let r = solve_lm_schedule(
            &sdf,
            &init,
            &pts,
            &LmOptions::default(),
            &[0.05, 0.02, 0.01],
        );
        lm.push((r.iterations as f64, t.elapsed().as_secs_f64() * 1e3, r.pose));
        let t = Instant::now();
        let mut o = GdOptions {
            max_iterations: 2000,
            ..GdOptions::default()
        };
        o.energy.gate = Some(0.02);
        let r1 = solve_gradient_descent(&sdf, &init, &pts, &o);
        o.energy.gate = Some(0.01);
        let r2 = solve_gradient_descent(&sdf, &r1.pose, &pts, &o);
        gd.push((
            (r1.iterations + r2.iterations) as f64,
            t.elapsed().as_secs_f64() * 1e3,
            r2.pose,
        ));
    }
    let figures = |runs: &[(f64, f64, Pose)]| {
        let it: Vec<f64> = runs.iter().map(|r| r.0).collect();
        let ms: Vec<f64> = runs.iter().map(|r| r.1).collect();
        let te: Vec<f64> = runs
            .iter()
            .map(|r| translation_distance(&r.2, &truth) * 1e3)
            .collect();
        let re: Vec<f64> = runs
            .iter()
            .map(|r| rotation_angle_between(&r.2, &truth).to_degrees())
            .collect();
        let adds = runs
            .iter()
            .map(|r| add_s(&sdf, &r.2, &truth) * 1e3)
            .fold(0.0, f64::max);
        SolverFigures {
            iterations_p50: median(&it),
            time_ms_p50: median(&ms),
            translation_error_mm_p50: median(&te),
            rotation_error_deg_p50: median(&re),
            add_s_mm_max: adds,
        }
    };
    Ok(SolveBench {
        object: name.to_owned(),
        points: pts.len(),
        init_translation_mm: init_mm,
        init_rotation_deg: init_deg,
        trials: trials.max(1),
        lm: figures(&lm),
        gradient_descent: figures(&gd),
    })
}

/// p50 of a count.
#[derive(Debug, Serialize, Clone, Copy)]
pub struct Median {
    /// Median.
    pub p50: f64,
}

/// Result of `dexrig bench fit`.
#[derive(Debug, Serialize)]
pub struct FitBench {
    /// Per-frame warm-started hand + 1 object solve (ms).
    pub fit_ms: Quantiles,
    /// LM linearisations per frame.
    pub iterations: Median,
    /// Points per frame (fused, downsampled).
    pub points: usize,
    /// Rayon threads.
    pub threads: usize,
    /// Frames timed.
    pub frames: usize,
    /// Mean hand MPJPE against truth over the frames (mm).
    pub hand_mpjpe_mm: f64,
    /// Mean object ADD-S against truth (mm).
    pub object_add_s_mm: f64,
    /// Forward kinematics + skinning + BVH refit (ms, p50).
    pub fk_skin_refit_ms: f64,
    /// One linearisation: hand + object E_depth and Jacobian over all points (ms, p50).
    pub linearize_ms: f64,
    /// Whether the object used a distance grid.
    pub object_grid: bool,
    /// Hand triangles.
    pub hand_triangles: usize,
    /// The hand's per-bone grids (built and measured whether or not the solve used them).
    pub hand_grid: HandGridBench,
}

/// The hand's per-bone distance grids in `dexrig bench fit`.
#[derive(Debug, Serialize)]
pub struct HandGridBench {
    /// Whether the solve's early passes used them (`JointOptions::hand_grid`).
    pub used: bool,
    /// Exact-mesh linearisations after the grid passes.
    pub exact_iterations: usize,
    /// Node spacing (m).
    pub voxel_m: f64,
    /// Padding around each bone's triangles (m).
    pub padding_m: f64,
    /// Build time of all bone grids (ms, once, `threads` threads).
    pub build_ms: f64,
    /// Nodes over all grids.
    pub nodes: usize,
    /// Memory of the nodes (MB).
    pub memory_mb: f64,
    /// Per bone: error of the grid distance against the exact distance to the bone's
    /// triangles, on points within ±3 mm of its surface (rest frame).
    pub bones: Vec<BoneGridBench>,
    /// Worst per-bone RMS error (mm).
    pub err_rms_mm_max: f64,
    /// Worst per-bone max error (mm).
    pub err_max_mm: f64,
}

/// One bone grid's accuracy.
#[derive(Debug, Serialize)]
pub struct BoneGridBench {
    /// MANO joint index.
    pub bone: usize,
    /// Hand triangles in its subset.
    pub triangles: usize,
    /// Nodes per axis.
    pub dims: [usize; 3],
    /// Test points near its surface.
    pub points: usize,
    /// RMS |grid − exact| (mm).
    pub err_rms_mm: f64,
    /// Max |grid − exact| (mm).
    pub err_max_mm: f64,
}

/// The scripted grasp of `bench fit`: the hand model, its shape, and the script of hand and
/// object poses.
struct Grasp<'a> {
    model: &'a dexrig_fit::hand::HandModel,
    shaped: &'a dexrig_fit::hand::ShapedHand,
    script: &'a dexrig_sim::grasp::GraspScript,
}

/// The sim rig of `bench fit`: DexYCB-like, 1280×720 (a D415 mode) so the fused cloud has
/// more points than the budget `points`.
fn fit_rig(points: usize) -> SimRig {
    let mut rig = SimRig::dexycb_like(5);
    for cam in &mut rig.cameras {
        cam.intrinsics = dexrig_fit::camera::Intrinsics {
            width: 1280,
            height: 720,
            fx: 920.0,
            fy: 920.0,
            cx: 639.5,
            cy: 359.5,
        };
    }
    rig.budget = points;
    rig.voxel_m = 0.0005;
    rig
}

/// The fused clouds the rig sees of the first `n` frames of the grasp: the hand with its
/// forearm, and the can.
fn render_clouds(rig: &mut SimRig, g: &Grasp<'_>, can: &Mesh, n: usize) -> Vec<Vec<Vec3>> {
    use dexrig_fit::render::RenderItem;
    use dexrig_sim::grasp::{forearm_mesh, hand_with_forearm};
    let (model, shaped, script) = (g.model, g.shaped, g.script);
    let arm = forearm_mesh();
    (0..n)
        .map(|k| {
            let posed = model.pose(shaped, &script.hand[k]);
            let [hand, forearm] = hand_with_forearm(model, shaped, &script.hand[k], &posed, &arm);
            let items = [
                hand,
                forearm,
                RenderItem {
                    vertices: can.vertices(),
                    faces: can.faces(),
                    pose: script.object[k],
                },
            ];
            rig.observe_items(&items)
        })
        .collect()
}

/// The hand's per-bone grids, built (and timed) before the timed frames, as a tracker builds
/// them on its first solve, each measured against the exact mesh.
fn hand_grid_bench(
    pool: &rayon::ThreadPool,
    tracker: &mut dexrig_fit::joint::JointTracker<'_>,
    model: &dexrig_fit::hand::HandModel,
    opts: &dexrig_fit::joint::JointOptions,
) -> anyhow::Result<HandGridBench> {
    // Built before the timed frames (a tracker builds them on its first solve).
    let (grid_build_ms, bones) = pool.install(|| -> anyhow::Result<_> {
        let t = Instant::now();
        tracker.hand.build_bone_grids()?;
        let build_ms = t.elapsed().as_secs_f64() * 1e3;
        let grids = tracker
            .hand
            .bone_grids()
            .ok_or_else(|| anyhow::anyhow!("no bone grids"))?;
        let bones: Vec<BoneGridBench> = grids
            .grids()
            .iter()
            .map(|g| {
                let pts = g.near_surface_points(model, &tracker.hand.shaped, 4, 0.003, 7);
                let (rms, max, n) = g.error_against_exact(&pts);
                BoneGridBench {
                    bone: g.bone(),
                    triangles: g.triangles().len(),
                    dims: g.dims(),
                    points: n,
                    err_rms_mm: rms * 1e3,
                    err_max_mm: max * 1e3,
                }
            })
            .collect();
        Ok((build_ms, bones))
    })?;
    let g = tracker.hand.bone_grids();
    Ok(HandGridBench {
        used: opts.hand_grid,
        exact_iterations: opts.hand_grid_exact_iterations,
        voxel_m: tracker.hand.bone_grid_options().voxel_m,
        padding_m: tracker.hand.bone_grid_options().padding_m,
        build_ms: grid_build_ms,
        nodes: g.map_or(0, |g| g.node_count()),
        memory_mb: g.map_or(0, |g| g.memory_bytes()) as f64 / 1e6,
        err_rms_mm_max: bones.iter().map(|b| b.err_rms_mm).fold(0.0, f64::max),
        err_max_mm: bones.iter().map(|b| b.err_max_mm).fold(0.0, f64::max),
        bones,
    })
}

/// Per timed frame (`start` on) of the tracker over `clouds`: its time (ms), its LM passes,
/// the hand's MPJPE (mm) and the can's ADD-S (mm).
fn time_frames(
    pool: &rayon::ThreadPool,
    tracker: &mut dexrig_fit::joint::JointTracker<'_>,
    clouds: &[Vec<Vec3>],
    start: usize,
    g: &Grasp<'_>,
    can_sdf: &MeshSdf,
) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let (model, shaped, script) = (g.model, g.shaped, g.script);
    let (mut ms, mut its, mut mpjpe, mut adds) = (vec![], vec![], vec![], vec![]);
    pool.install(|| {
        for (k, cloud) in clouds.iter().enumerate() {
            let t = Instant::now();
            let f = tracker.update(cloud);
            let dt = t.elapsed().as_secs_f64() * 1e3;
            if k >= start {
                ms.push(dt);
                its.push(f.report.iterations as f64);
                let truth = model.pose(shaped, &script.hand[k]).keypoints(model);
                let est = tracker.hand.keypoints();
                mpjpe.push(
                    est.iter()
                        .zip(&truth)
                        .map(|(a, b)| (a - b).norm())
                        .sum::<f64>()
                        / 21.0
                        * 1e3,
                );
                adds.push(add_s(can_sdf, &tracker.objects[0].pose, &script.object[k]) * 1e3);
            }
        }
    });
    (ms, its, mpjpe, adds)
}

/// The breakdown on the tracker's state after the last frame `last`: forward kinematics +
/// skinning + BVH refit, and one linearisation (ms, medians).
fn breakdown(
    pool: &rayon::ThreadPool,
    tracker: &mut dexrig_fit::joint::JointTracker<'_>,
    last: &[Vec3],
) -> (f64, f64) {
    use dexrig_fit::joint::{hand_energy_and_gradient, HandHistory, JointOptions};
    let pose = tracker.hand.pose;
    pool.install(|| {
        let mut fk = Vec::new();
        for _ in 0..30 {
            let t = Instant::now();
            tracker.hand.set_pose(pose);
            fk.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let mut lin = Vec::new();
        for _ in 0..15 {
            let t = Instant::now();
            std::hint::black_box(hand_energy_and_gradient(
                &tracker.hand,
                &tracker.objects,
                last,
                &HandHistory::default(),
                &JointOptions::default(),
            ));
            lin.push(t.elapsed().as_secs_f64() * 1e3);
        }
        (median(&fk), median(&lin))
    })
}

/// Times the joint tracker on the scripted grasp (frames from the closing phase on).
pub fn bench_fit(
    points: usize,
    threads: usize,
    frames: usize,
    object_grid: bool,
    opts: dexrig_fit::joint::JointOptions,
) -> anyhow::Result<FitBench> {
    use dexrig_fit::hand::{default_hand, Side};
    use dexrig_fit::joint::{HandState, JointTracker, ObjectState};
    use dexrig_fit::mesh::shapes::builtin;
    use dexrig_sim::grasp::{grasp_script, GRASP_FRAMES};

    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()?;
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let can = builtin("cylinder").ok_or_else(|| anyhow::anyhow!("no built-in cylinder"))?;
    let can_sdf = MeshSdf::new(&can, "can")?;
    let grid = if object_grid {
        Some(SdfGrid::new(&can_sdf, "can", 0.002, 0.02)?)
    } else {
        None
    };
    let script = grasp_script(&model, &shaped, &can_sdf, GRASP_FRAMES);
    let grasp = Grasp {
        model: &model,
        shaped: &shaped,
        script: &script,
    };
    let mut rig = fit_rig(points);
    let start = GRASP_FRAMES * 3 / 10;
    let frames = frames.max(1).min(GRASP_FRAMES - start);
    // Render everything first, so only fitting is timed.
    let clouds = render_clouds(&mut rig, &grasp, &can, start + frames);
    let hs = HandState::new(model.clone(), &[0.0; 10], script.hand[0])?;
    let objects = vec![ObjectState {
        sdf: &can_sdf,
        grid: grid.as_ref(),
        pose: script.object[0],
    }];
    let mut tracker = JointTracker::new(hs, objects, opts);
    let hand_grid = hand_grid_bench(&pool, &mut tracker, &model, &opts)?;
    let (ms, its, mpjpe, adds) = time_frames(&pool, &mut tracker, &clouds, start, &grasp, &can_sdf);
    // Breakdown on the last frame's state.
    let last = clouds.last().map_or(&[][..], |c| &c[..]);
    let (fk, lin) = breakdown(&pool, &mut tracker, last);
    let n_points = clouds.last().map_or(0, Vec::len);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    Ok(FitBench {
        fit_ms: Quantiles::of(&ms),
        iterations: Median { p50: median(&its) },
        points: n_points,
        threads: threads.max(1),
        frames,
        hand_mpjpe_mm: mean(&mpjpe),
        object_add_s_mm: mean(&adds),
        fk_skin_refit_ms: fk,
        linearize_ms: lin,
        object_grid,
        hand_triangles: model.faces.len(),
        hand_grid,
    })
}

/// The arguments of `dexrig bench sdf`.
#[derive(clap::Args, Debug)]
pub struct SdfBenchArgs {
    /// Mesh (.obj/.ply, metres) or builtin:NAME.
    #[arg(long)]
    pub mesh: String,
    /// Points: raw little-endian f32 x,y,z triples (metres).
    #[arg(long)]
    pub points: PathBuf,
    /// Rayon threads, 1–256.
    #[arg(long, default_value_t = 1, value_parser = flag::threads)]
    pub threads: usize,
    /// Association gate (m, above 0, at most 10): only points within it are associated (and
    /// cheap to reject).
    #[arg(long, value_parser = flag::gate_m)]
    pub max_dist: Option<f64>,
    /// Timed passes over all points (the median is reported), 1–1000.
    #[arg(long, default_value_t = 15, value_parser = flag::passes)]
    pub passes: usize,
    /// Also build and time a precomputed distance grid of this node spacing (m, 0.0005–0.1),
    /// and report its error against the exact distance.
    #[arg(long, value_parser = flag::grid_m)]
    pub grid: Option<f64>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig bench sdf` ([`bench_sdf`]) and prints its figures.
///
/// # Errors
/// The mesh or the points cannot be read, or as [`bench_sdf`].
pub fn sdf_command(a: SdfBenchArgs) -> anyhow::Result<ExitCode> {
    let (_, m) = load_any_mesh(&a.mesh)?;
    let pts = points_io::read_points(&a.points)?;
    let r = bench_sdf(&m, &pts, a.threads, a.max_dist, a.passes, a.grid)?;
    report(&r, a.json, |r| {
        println!(
            "{} triangles, {} points, {} threads, gate {:?}: {:.3} M queries/s (median of {} passes, {:.2} ms each); BVH build {:.2} ms",
            r.triangles, r.points, r.threads, r.max_dist_m, r.queries_per_s / 1e6, r.passes, r.pass_ms_p50, r.build_ms
        );
        println!(
            "  warm-started (previous pass's triangles as bounds): {:.3} M queries/s",
            r.warm_queries_per_s / 1e6
        );
        if let Some(g) = &r.grid {
            println!(
                "  grid {} m: {:.3} M lookups/s, build {:.0} ms, {:.1} MB, error rms {:.3} mm max {:.3} mm",
                g.voxel_m, g.queries_per_s / 1e6, g.build_ms, g.memory_mb, g.rms_error_m * 1e3, g.max_error_m * 1e3
            );
        }
    })?;
    Ok(ExitCode::SUCCESS)
}

/// The arguments of `dexrig bench solve`.
#[derive(clap::Args, Debug)]
pub struct SolveBenchArgs {
    /// Mesh (.obj/.ply, metres) or builtin:NAME.
    #[arg(long, default_value = "builtin:box")]
    pub mesh: String,
    /// Perturbed starts, 1–10000.
    #[arg(long, default_value_t = 10, value_parser = flag::trials)]
    pub trials: usize,
    /// Initial translation error (mm, 0–1000).
    #[arg(long, default_value_t = 20.0, value_parser = flag::init_mm)]
    pub init_mm: f64,
    /// Initial rotation error (deg, 0–180).
    #[arg(long, default_value_t = 10.0, value_parser = flag::init_deg)]
    pub init_deg: f64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig bench solve` ([`bench_solve`]) and prints its figures.
///
/// # Errors
/// The mesh cannot be read, or as [`bench_solve`].
pub fn solve_command(a: SolveBenchArgs) -> anyhow::Result<ExitCode> {
    let (name, m) = load_any_mesh(&a.mesh)?;
    let r = bench_solve(&name, &m, a.trials, a.init_mm, a.init_deg, 1)?;
    report(&r, a.json, |r| {
        println!(
            "{}: {} points, start {} mm / {} deg, {} trials",
            r.object, r.points, r.init_translation_mm, r.init_rotation_deg, r.trials
        );
        for (label, f) in [("LM", &r.lm), ("gradient descent", &r.gradient_descent)] {
            println!(
                "  {label:17} passes p50 {:6.0}  time p50 {:8.2} ms  error p50 {:.3} mm {:.3} deg  ADD-S max {:.3} mm",
                f.iterations_p50, f.time_ms_p50, f.translation_error_mm_p50, f.rotation_error_deg_p50, f.add_s_mm_max
            );
        }
    })?;
    Ok(ExitCode::SUCCESS)
}

/// The arguments of `dexrig bench fit`.
#[derive(clap::Args, Debug)]
pub struct FitBenchArgs {
    /// Point budget per frame (fused cloud voxel-downsampled to at most this), 100–2000000.
    #[arg(long, default_value_t = 20000, value_parser = flag::budget_points)]
    pub points: usize,
    /// Rayon threads, 1–256.
    #[arg(long, default_value_t = 2, value_parser = flag::threads)]
    pub threads: usize,
    /// Frames timed (from the start of the grasp's closing phase), 1–10000.
    #[arg(long, default_value_t = 60, value_parser = flag::bench_frames)]
    pub frames: usize,
    /// Exact BVH for the object instead of its 2 mm distance grid.
    #[arg(long)]
    pub exact_object: bool,
    /// Early LM passes on the hand's per-bone grids, then exact ones (default: exact only).
    #[arg(long)]
    pub hand_grid: bool,
    /// Exact-mesh linearisations after the hand's grid passes, 0–50.
    #[arg(long, default_value_t = dexrig_fit::joint::JointOptions::default().hand_grid_exact_iterations, value_parser = flag::iterations0)]
    pub hand_exact_iterations: usize,
    /// Most LM linearisations per frame, 1–50.
    #[arg(long, default_value_t = dexrig_fit::joint::JointOptions::default().max_iterations, value_parser = flag::iterations)]
    pub max_iterations: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig bench fit` ([`bench_fit`]) and prints its figures.
///
/// # Errors
/// As [`bench_fit`].
pub fn fit_command(a: FitBenchArgs) -> anyhow::Result<ExitCode> {
    let opts = dexrig_fit::joint::JointOptions {
        max_iterations: a.max_iterations,
        hand_grid: a.hand_grid,
        hand_grid_exact_iterations: a.hand_exact_iterations,
        ..Default::default()
    };
    let r = bench_fit(a.points, a.threads, a.frames, !a.exact_object, opts)?;
    report(&r, a.json, |r| {
        println!(
            "{} points, {} threads, {} frames: fit p50 {:.1} ms p99 {:.1} ms, {:.0} LM passes; FK+skin+refit {:.2} ms, one linearisation {:.2} ms; hand MPJPE {:.2} mm, object ADD-S {:.2} mm",
            r.points, r.threads, r.frames, r.fit_ms.p50, r.fit_ms.p99, r.iterations.p50, r.fk_skin_refit_ms, r.linearize_ms, r.hand_mpjpe_mm, r.object_add_s_mm
        );
    })?;
    Ok(ExitCode::SUCCESS)
}

/// The arguments of `dexrig bench points`.
#[derive(clap::Args, Debug)]
pub struct PointsArgs {
    /// Mesh (.obj/.ply, metres) or builtin:NAME.
    #[arg(long)]
    pub mesh: String,
    /// Number of points, 1–20000000 (what `bench sdf --points` reads).
    #[arg(long, value_parser = flag::point_count)]
    pub count: usize,
    /// RMS distance from the surface (m, 0–1).
    #[arg(long, default_value_t = 0.005, value_parser = flag::shell_m)]
    pub shell: f64,
    /// Seed.
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
}

/// Runs `dexrig bench points`: the point file for `bench sdf`; SIGINT, SIGTERM and SIGHUP
/// remove it unfinished.
///
/// # Errors
/// The output may not be written there, the mesh cannot be read, or a write error.
pub fn points_command(a: PointsArgs) -> anyhow::Result<ExitCode> {
    remove_outputs_on_stop("bench points")?;
    let file = output(&a.out, a.force, &[Path::new(&a.mesh)])?;
    let (_, m) = load_any_mesh(&a.mesh)?;
    let pts = points_io::near_surface_points(&m, a.count, a.shell, a.seed);
    points_io::write_points(file.temp_path(), &pts)?;
    file.commit()?;
    println!("wrote {} points to {}", pts.len(), a.out.display());
    Ok(ExitCode::SUCCESS)
}
