//! `dexrig refine`: depth refinement of 6D pose estimates in BOP format (the "+ depth ref"
//! column of DexYCB's Table 3).
//!
//! For each estimate, the model is rendered at the estimated pose to find its image region;
//! the depth pixels in that region (expanded by a margin) are back-projected to the camera frame,
//! and a coarse-to-fine robust LM solve (association gates 20 → 10 → 5 mm, Huber 5 mm) moves
//! the model onto them. Occluders in front of the object and background behind it fall outside
//! the gates. One bad estimate never stops the others: rows that cannot be refined are written
//! unchanged and reported.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::math::{pose_from_rt, rotation_row_major, Pose, Vec3};
use dexrig_fit::mesh::{load_mesh_repaired, Mesh, MeshUnits};
use dexrig_fit::render::{render_depth, DepthImage as RenderedDepth, RenderItem};
use dexrig_fit::sdf::MeshSdf;
use dexrig_fit::solver::{solve_lm_schedule, LmOptions};

use crate::bop_io::{
    depth_png_path, read_depth_png, read_estimates, read_scene_camera, scene_camera_path,
    write_estimates, DepthImage, Estimate, SceneCamera,
};

/// Refinement parameters.
#[derive(Debug, Clone)]
pub struct RefineOptions {
    /// Units of the model files.
    pub model_units: MeshUnits,
    /// Association gates (m), coarse to fine.
    pub gates_m: Vec<f64>,
    /// Pixels added around the rendered model's bounding box.
    pub margin_px: u32,
    /// At most this many depth points per estimate (evenly subsampled).
    pub max_points: usize,
    /// Fewer inliers than this at the end and the estimate is kept unrefined.
    pub min_inliers: usize,
    /// A refinement whose result is farther than this from the estimate (ADD-S between the
    /// two, m, so a symmetric object turning about its axis is not a divergence) is rejected
    /// as a divergence.
    pub max_shift_m: f64,
    /// Ring points (outside the model's silhouette at the estimate) within this (m) of one
    /// plane, if at least half of them are, mark a supporting surface; points within 1.5× this
    /// of it are dropped (0: keep everything).
    pub plane_m: f64,
    /// Besides the estimate itself, the refinement also starts from the estimate moved by ± this
    /// (m) along each camera axis, and keeps the best result (0: the estimate only).
    pub start_offset_m: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            model_units: MeshUnits::Millimetres,
            gates_m: vec![0.02, 0.01, 0.005],
            margin_px: 12,
            max_points: 4000,
            min_inliers: 50,
            max_shift_m: 0.04,
            start_offset_m: 0.012,
            plane_m: 0.004,
        }
    }
}

/// One estimate that was not refined, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Skipped {
    /// 1-based line in the input CSV.
    pub line: usize,
    /// Why (names the file, line and field where there is one).
    pub reason: String,
}

/// What a refine run did.
#[derive(Debug, Default)]
pub struct RefineSummary {
    /// Rows written to the output.
    pub written: usize,
    /// Rows refined.
    pub refined: usize,
    /// Rows written unchanged, with the reason.
    pub skipped: Vec<Skipped>,
    /// Malformed input rows (not written), as messages naming file, line and field.
    pub malformed: Vec<String>,
}

/// A model ready for refinement: its mesh (for the region of interest) and its BVH (object
/// frame, m).
pub struct RefineModel {
    /// The mesh.
    pub mesh: Mesh,
    /// Its BVH.
    pub sdf: MeshSdf,
}

impl RefineModel {
    /// Builds the BVH.
    ///
    /// # Errors
    /// The mesh is degenerate (named).
    pub fn new(mesh: Mesh, name: &str) -> Result<Self, dexrig_fit::sdf::SdfError> {
        let sdf = MeshSdf::new(&mesh, name)?;
        Ok(Self { mesh, sdf })
    }
}

/// Why one estimate was not refined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NotRefined {
    /// Fewer depth points near the estimate than `min_inliers`.
    FewPoints(usize),
    /// Fewer points within the finest gate of the refined model than `min_inliers`.
    FewInliers(usize),
    /// The refinement moved it farther than `max_shift_m` or `max_rotation_rad`.
    Diverged,
}

type Model = RefineModel;

/// Errors that stop the whole run (the estimates or camera file cannot be read, or the output
/// cannot be written). Per-estimate problems are [`Skipped`] instead.
#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    /// A BOP file problem.
    #[error(transparent)]
    Bop(#[from] crate::bop_io::BopError),
    /// The output could not be written.
    #[error("{path}: cannot write output: {cause}")]
    Output {
        /// Output path.
        path: PathBuf,
        /// Cause (in the message only, so `{:#}` chains do not repeat it).
        cause: std::io::Error,
    },
}

/// The YCB-Video objects (BOP `ycbv`) by `obj_id` − 1, as the YCB scans are named: the same
/// 21 classes in the same order as DexYCB's YCB ids.
pub use crate::import_dexycb::YCB_CLASSES as YCBV_NAMES;

/// Finds `obj_{id:06}.ply` or `.obj` in `models_dir` (BOP's names), else the YCB scan of
/// YCB-Video object `obj_id` by its name (`003_cracker_box.obj` for 2, [`YCBV_NAMES`]).
pub fn model_path(models_dir: &Path, obj_id: u32) -> Option<PathBuf> {
    let bop = ["ply", "obj"]
        .iter()
        .map(|ext| models_dir.join(format!("obj_{obj_id:06}.{ext}")));
    let ycb = (obj_id as usize)
        .checked_sub(1)
        .and_then(|i| YCBV_NAMES.get(i))
        .into_iter()
        .flat_map(|n| ["obj", "ply"].map(|ext| models_dir.join(format!("{n}.{ext}"))));
    bop.chain(ycb).find(|p| p.is_file())
}

/// Runs the refinement over `estimates`, writing `out`.
///
/// # Errors
/// Only for problems that stop everything: see [`RefineError`].
pub fn run(
    scene_dir: &Path,
    models_dir: &Path,
    estimates: &Path,
    out: &Path,
    opts: &RefineOptions,
) -> Result<RefineSummary, RefineError> {
    let parsed = read_estimates(estimates)?;
    let cameras = read_scene_camera(&scene_camera_path(scene_dir))?;
    let mut summary = RefineSummary {
        malformed: parsed.errors.iter().map(ToString::to_string).collect(),
        ..Default::default()
    };
    let mut depth_cache: BTreeMap<u32, Result<DepthImage, String>> = BTreeMap::new();
    let mut model_cache: BTreeMap<u32, Result<Model, String>> = BTreeMap::new();
    let mut rows: Vec<Estimate> = Vec::with_capacity(parsed.estimates.len());
    let mut image_time: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    let est_name = estimates.display().to_string();
    for est in &parsed.estimates {
        let started = Instant::now();
        let result = refine_one(
            est,
            scene_dir,
            models_dir,
            &cameras,
            &mut depth_cache,
            &mut model_cache,
            opts,
            &est_name,
        );
        *image_time.entry((est.scene_id, est.im_id)).or_insert(0.0) +=
            started.elapsed().as_secs_f64();
        match result {
            Ok(pose) => {
                let mut row = est.clone();
                row.r = rotation_row_major(&pose);
                let t = pose.translation.vector * 1000.0;
                row.t_mm = [t.x, t.y, t.z];
                rows.push(row);
                summary.refined += 1;
            }
            Err(reason) => {
                rows.push(est.clone());
                summary.skipped.push(Skipped {
                    line: est.line,
                    reason,
                });
            }
        }
    }
    // BOP expects one run time per image: the estimator's time plus all refinement on it.
    for row in &mut rows {
        let extra = image_time
            .get(&(row.scene_id, row.im_id))
            .copied()
            .unwrap_or(0.0);
        row.time_s = if row.time_s >= 0.0 {
            row.time_s + extra
        } else {
            extra
        };
    }
    let file = std::fs::File::create(out).map_err(|cause| RefineError::Output {
        path: out.to_owned(),
        cause,
    })?;
    write_estimates(std::io::BufWriter::new(file), &rows).map_err(|cause| RefineError::Output {
        path: out.to_owned(),
        cause,
    })?;
    summary.written = rows.len();
    Ok(summary)
}

#[allow(clippy::too_many_arguments)]
fn refine_one(
    est: &Estimate,
    scene_dir: &Path,
    models_dir: &Path,
    cameras: &BTreeMap<u32, SceneCamera>,
    depth_cache: &mut BTreeMap<u32, Result<DepthImage, String>>,
    model_cache: &mut BTreeMap<u32, Result<Model, String>>,
    opts: &RefineOptions,
    est_name: &str,
) -> Result<Pose, String> {
    let cam = cameras.get(&est.im_id).ok_or_else(|| {
        format!(
            "{est_name}:{}: field 'im_id': image {} has no entry in {}",
            est.line,
            est.im_id,
            scene_camera_path(scene_dir).display()
        )
    })?;
    let depth = depth_cache
        .entry(est.im_id)
        .or_insert_with(|| {
            read_depth_png(&depth_png_path(scene_dir, est.im_id)).map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|e| format!("{est_name}:{}: {e}", est.line))?;
    let model = model_cache
        .entry(est.obj_id)
        .or_insert_with(|| load_model(models_dir, est.obj_id, opts.model_units))
        .as_ref()
        .map_err(|e| format!("{est_name}:{}: field 'obj_id': {e}", est.line))?;
    let t = Vec3::new(est.t_mm[0], est.t_mm[1], est.t_mm[2]) / 1000.0;
    let init = pose_from_rt(&est.r, &t);
    refine_estimate(model, &init, cam, depth, opts).map_err(|e| match e {
        NotRefined::FewPoints(n) => format!(
            "{est_name}:{}: only {n} depth points near the estimate",
            est.line
        ),
        NotRefined::FewInliers(n) => format!(
            "{est_name}:{}: only {n} depth points within {} m of the model",
            est.line,
            opts.gates_m.last().copied().unwrap_or(0.0)
        ),
        NotRefined::Diverged => format!(
            "{est_name}:{}: refinement diverged (every start ended more than {} m ADD-S from the estimate); kept the estimate",
            est.line,
            opts.max_shift_m
        ),
    })
}

/// Refines one estimate `init` (`T_camera_object`) on one depth image: the region of interest
/// around the model rendered at `init`, then a coarse-to-fine robust LM solve
/// ([`RefineOptions::gates_m`]). What `dexrig refine` does per row, and what `dexrig bench
/// refine` measures.
///
/// # Errors
/// [`NotRefined`]: too few points, too few inliers, or a divergence.
pub fn refine_estimate(
    model: &RefineModel,
    init: &Pose,
    cam: &SceneCamera,
    depth: &DepthImage,
    opts: &RefineOptions,
) -> Result<Pose, NotRefined> {
    let (points, step) = roi_points(model, init, cam, depth, opts);
    if points.len() < opts.min_inliers {
        return Err(NotRefined::FewPoints(points.len()));
    }
    let camera = pinhole(cam, depth);
    // Multi-start: the estimate, and the estimate moved by ±`start_offset_m` along each camera
    // axis. Each is refined coarse to fine; the best by rendering and comparing with the depth
    // wins.
    let mut starts = vec![*init];
    if opts.start_offset_m > 0.0 {
        for axis in 0..3 {
            for sign in [-1.0, 1.0] {
                let mut d = Vec3::zeros();
                d[axis] = sign * opts.start_offset_m;
                starts.push(Pose::from_parts(
                    nalgebra::Translation3::from(init.translation.vector + d),
                    init.rotation,
                ));
            }
        }
    }
    let mut best: Option<(f64, dexrig_fit::solver::SolveReport)> = None;
    let mut rendered = RenderedDepth::empty(depth.width, depth.height);
    // The estimate's own start's inliers, to say why nothing was refined.
    let mut first_inliers = None;
    for start in &starts {
        let r = solve_lm_schedule(
            &model.sdf,
            start,
            &points,
            &LmOptions::default(),
            &opts.gates_m,
        );
        first_inliers.get_or_insert(r.inliers);
        if r.inliers < opts.min_inliers
            || dexrig_fit::metrics::add_s(&model.sdf, &r.pose, init) > opts.max_shift_m
        {
            continue;
        }
        let score = render_score(model, &r.pose, &camera, cam, depth, step, &mut rendered);
        if best.as_ref().is_none_or(|(b, _)| score > *b) {
            best = Some((score, r));
        }
    }
    match best {
        Some((_, r)) => Ok(r.pose),
        None => match first_inliers {
            Some(n) if n < opts.min_inliers => Err(NotRefined::FewInliers(n)),
            _ => Err(NotRefined::Diverged),
        },
    }
}

/// The plane (unit normal n, offset d: n·p = d) that at least half of `pts` lie within `tol`
/// (m) of, by RANSAC (200 deterministic draws); `None` without one.
fn dominant_plane(pts: &[Vec3], tol: f64) -> Option<(Vec3, f64)> {
    if pts.len() < 50 {
        return None;
    }
    let mut rng = dexrig_fit::rng::Rng::new(0x5eed);
    let step = pts.len().div_ceil(2000).max(1);
    let sample: Vec<&Vec3> = pts.iter().step_by(step).collect();
    let mut best: Option<(usize, Vec3, f64)> = None;
    for _ in 0..200 {
        let pick = |r: &mut dexrig_fit::rng::Rng| pts[(r.next_u64() % pts.len() as u64) as usize];
        let (a, b, c) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
        let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-9) else {
            continue;
        };
        let d = n.dot(&a);
        let count = sample.iter().filter(|p| (n.dot(p) - d).abs() < tol).count();
        if best.as_ref().is_none_or(|(k, _, _)| count > *k) {
            best = Some((count, n, d));
        }
    }
    best.filter(|(k, _, _)| 2 * k >= sample.len())
        .map(|(_, n, d)| (n, d))
}

/// The BOP camera as a pinhole at the camera frame's origin.
fn pinhole(cam: &SceneCamera, depth: &DepthImage) -> Camera {
    bop_pinhole(cam, depth.width, depth.height)
}

/// The BOP camera of a `width`×`height` image as a pinhole at the camera frame's origin (the
/// camera frame is the world frame).
pub fn bop_pinhole(cam: &SceneCamera, width: u32, height: u32) -> Camera {
    Camera {
        serial: String::new(),
        intrinsics: Intrinsics {
            width,
            height,
            fx: cam.fx,
            fy: cam.fy,
            cx: cam.cx,
            cy: cam.cy,
        },
        pose: Pose::identity(),
    }
}

/// Render-and-compare score of `pose`: of every `step`-th pixel where the model renders, those
/// whose measured depth agrees with the model's within 5 mm, less those whose measured depth
/// lies more than 10 mm behind it (the camera sees through where the model would be). Pixels
/// where something is measured in front (an occluder) count neither way.
fn render_score(
    model: &RefineModel,
    pose: &Pose,
    camera: &Camera,
    cam: &SceneCamera,
    depth: &DepthImage,
    step: usize,
    rendered: &mut RenderedDepth,
) -> f64 {
    rendered.clear();
    let item = RenderItem {
        vertices: model.mesh.vertices(),
        faces: model.mesh.faces(),
        pose: *pose,
    };
    render_depth(camera, &[item], rendered);
    let mut score = 0.0;
    let mut k = 0usize;
    for (i, z) in rendered.data.iter().enumerate() {
        if *z <= 0.0 {
            continue;
        }
        k += 1;
        if !k.is_multiple_of(step.max(1)) {
            continue;
        }
        let raw = depth.data.get(i).copied().unwrap_or(0);
        if raw == 0 {
            continue;
        }
        let measured = f64::from(raw) * cam.depth_scale_mm / 1000.0;
        let diff = measured - f64::from(*z);
        if diff.abs() < 0.005 {
            score += 1.0;
        } else if diff > 0.01 {
            score -= 1.0;
        }
    }
    score
}

/// Loads and repairs model `obj_id` from `models_dir` ([`model_path`]) and builds its BVH; the
/// error names the file or the folder.
pub fn load_model(models_dir: &Path, obj_id: u32, units: MeshUnits) -> Result<Model, String> {
    let path = model_path(models_dir, obj_id).ok_or_else(|| {
        format!(
            "no model obj_{obj_id:06}.ply or .obj (nor a YCB-Video scan by name) in {}",
            models_dir.display()
        )
    })?;
    let (mesh, _repair) = load_mesh_repaired(&path, units).map_err(|e| e.to_string())?;
    RefineModel::new(mesh, &path.display().to_string()).map_err(|e| e.to_string())
}

/// Depth points (camera frame, m) in the rendered model's bounding box plus a margin, within
/// the model's rendered depth range ± the coarsest gate, evenly subsampled to the budget; and
/// the subsampling step.
fn roi_points(
    model: &Model,
    pose: &Pose,
    cam: &SceneCamera,
    depth: &DepthImage,
    opts: &RefineOptions,
) -> (Vec<Vec3>, usize) {
    let camera = pinhole(cam, depth);
    let intrinsics = camera.intrinsics;
    let mut rendered = RenderedDepth::empty(depth.width, depth.height);
    let item = RenderItem {
        vertices: model.mesh.vertices(),
        faces: model.mesh.faces(),
        pose: *pose,
    };
    if render_depth(&camera, &[item], &mut rendered) == 0 {
        return (Vec::new(), 1);
    }
    let (mut u0, mut v0, mut u1, mut v1) = (u32::MAX, u32::MAX, 0, 0);
    let (mut zmin, mut zmax) = (f64::INFINITY, 0.0_f64);
    for v in 0..depth.height {
        for u in 0..depth.width {
            let z = f64::from(rendered.data[(v * depth.width + u) as usize]);
            if z > 0.0 {
                u0 = u0.min(u);
                v0 = v0.min(v);
                u1 = u1.max(u);
                v1 = v1.max(v);
                zmin = zmin.min(z);
                zmax = zmax.max(z);
            }
        }
    }
    let m = opts.margin_px;
    let (u0, v0) = (u0.saturating_sub(m), v0.saturating_sub(m));
    let (u1, v1) = (
        (u1 + m).min(depth.width - 1),
        (v1 + m).min(depth.height - 1),
    );
    let slack = opts.gates_m.first().copied().unwrap_or(0.02);
    let mut pts = Vec::new();
    // Outside the model's silhouette at the estimate: what it stands on or lies in front of.
    let mut ring = Vec::new();
    for v in v0..=v1 {
        for u in u0..=u1 {
            let Some(raw) = depth.get(u, v) else { continue };
            if raw == 0 {
                continue;
            }
            let z = f64::from(raw) * cam.depth_scale_mm / 1000.0;
            if z < zmin - slack || z > zmax + slack {
                continue;
            }
            let p = intrinsics.back_project(f64::from(u), f64::from(v), z);
            if rendered.data[(v * depth.width + u) as usize] <= 0.0 {
                ring.push(p);
            }
            pts.push(p);
        }
    }
    // The supporting plane (a table, a shelf): when most of the ring lies on one plane, its
    // points are dropped, so they cannot pull a small object into it.
    if opts.plane_m > 0.0 {
        if let Some((n, d)) = dominant_plane(&ring, opts.plane_m) {
            pts.retain(|p| (n.dot(p) - d).abs() > 1.5 * opts.plane_m);
        }
    }
    let mut step = 1;
    if pts.len() > opts.max_points {
        step = pts.len().div_ceil(opts.max_points);
        pts = pts.into_iter().step_by(step).collect();
    }
    (pts, step)
}

/// The command's arguments.
#[derive(clap::Args, Debug)]
pub struct RefineArgs {
    /// BOP scene folder: scene_camera.json and depth/{im_id:06d}.png.
    #[arg(long)]
    pub scene_dir: PathBuf,
    /// Folder with obj_{obj_id:06d}.ply or .obj models.
    #[arg(long)]
    pub models: PathBuf,
    /// Input estimates, BOP results CSV: scene_id,im_id,obj_id,score,R,t,time (t in mm).
    #[arg(long)]
    pub estimates: PathBuf,
    /// Output CSV, same format, refined R and t; time = estimator time + refinement time.
    #[arg(long)]
    pub out: PathBuf,
    /// Units of the model files: mm (BOP) or m.
    #[arg(long, default_value = "mm")]
    pub model_units: MeshUnits,
    /// Worker threads, 1–256 (results do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = crate::flag::threads)]
    pub threads: usize,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
}

/// Runs `dexrig refine` on `--threads` workers: SIGINT, SIGTERM and SIGHUP remove the
/// unfinished output; each malformed or unrefined row named on stderr, a one-line summary;
/// exit status 1 when any row was malformed or written unrefined.
///
/// # Errors
/// The output may not be written there, or as [`run`].
pub fn command(a: RefineArgs) -> anyhow::Result<std::process::ExitCode> {
    crate::cmd::remove_outputs_on_stop("refine")?;
    let scene_camera = a.scene_dir.join("scene_camera.json");
    let out = crate::cmd::output(&a.out, a.force, &[&a.estimates, &scene_camera])?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.max(1))
        .build()?;
    let opts = RefineOptions {
        model_units: a.model_units,
        ..Default::default()
    };
    let tmp = out.temp_path().to_path_buf();
    let s = pool.install(|| run(&a.scene_dir, &a.models, &a.estimates, &tmp, &opts))?;
    out.commit()?;
    for m in &s.malformed {
        eprintln!("error: {m} (row not written)");
    }
    for k in &s.skipped {
        eprintln!("warning: {} (written unrefined)", k.reason);
    }
    println!(
        "refined {} of {} estimates, {} written unrefined, {} malformed rows dropped -> {}",
        s.refined,
        s.refined + s.skipped.len(),
        s.skipped.len(),
        s.malformed.len(),
        a.out.display()
    );
    if !s.malformed.is_empty() || !s.skipped.is_empty() {
        return Ok(std::process::ExitCode::from(1));
    }
    Ok(std::process::ExitCode::SUCCESS)
}
