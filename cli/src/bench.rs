//! `dexrig bench …`: closest-point throughput (`sdf`), solver convergence (`solve`), and the
//! point-file generator the benchmark script uses (`points`).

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

/// Times the joint tracker on the scripted grasp (frames from the closing phase on).
pub fn bench_fit(
    points: usize,
    threads: usize,
    frames: usize,
    object_grid: bool,
    opts: dexrig_fit::joint::JointOptions,
) -> anyhow::Result<FitBench> {
    use dexrig_fit::hand::{default_hand, Side};
    use dexrig_fit::joint::{
        hand_energy_and_gradient, HandHistory, HandState, JointOptions, JointTracker, ObjectState,
    };
    use dexrig_fit::mesh::shapes::builtin;
    use dexrig_fit::render::RenderItem;
    use dexrig_sim::grasp::{forearm_mesh, grasp_script, hand_with_forearm, GRASP_FRAMES};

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
    let mut rig = SimRig::dexycb_like(5);
    // 1280×720 (a D415 mode) so the fused cloud has more points than the budget.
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
    let arm = forearm_mesh();
    let start = GRASP_FRAMES * 3 / 10;
    let frames = frames.max(1).min(GRASP_FRAMES - start);
    // Render everything first, so only fitting is timed.
    let clouds: Vec<Vec<Vec3>> = (0..start + frames)
        .map(|k| {
            let posed = model.pose(&shaped, &script.hand[k]);
            let [hand, forearm] = hand_with_forearm(&model, &shaped, &script.hand[k], &posed, &arm);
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
        .collect();
    let hs = HandState::new(model.clone(), &[0.0; 10], script.hand[0])?;
    let objects = vec![ObjectState {
        sdf: &can_sdf,
        grid: grid.as_ref(),
        pose: script.object[0],
    }];
    let mut tracker = JointTracker::new(hs, objects, opts);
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
                let pts = g.near_surface_points(&model, &tracker.hand.shaped, 4, 0.003, 7);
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
    let hand_grid = {
        let g = tracker.hand.bone_grids();
        HandGridBench {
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
        }
    };
    let (mut ms, mut its, mut mpjpe, mut adds) = (vec![], vec![], vec![], vec![]);
    pool.install(|| {
        for (k, cloud) in clouds.iter().enumerate() {
            let t = Instant::now();
            let f = tracker.update(cloud);
            let dt = t.elapsed().as_secs_f64() * 1e3;
            if k >= start {
                ms.push(dt);
                its.push(f.report.iterations as f64);
                let truth = model.pose(&shaped, &script.hand[k]).keypoints(&model);
                let est = tracker.hand.keypoints();
                mpjpe.push(
                    est.iter()
                        .zip(&truth)
                        .map(|(a, b)| (a - b).norm())
                        .sum::<f64>()
                        / 21.0
                        * 1e3,
                );
                adds.push(add_s(&can_sdf, &tracker.objects[0].pose, &script.object[k]) * 1e3);
            }
        }
    });
    // Breakdown on the last frame's state.
    let last = clouds.last().map_or(&[][..], |c| &c[..]);
    let pose = tracker.hand.pose;
    let (fk, lin) = pool.install(|| {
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
    });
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
