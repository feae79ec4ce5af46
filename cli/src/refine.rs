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
use dexrig_fit::math::{
    pose_from_rt, rotation_angle_between, rotation_row_major, translation_distance, Pose, Vec3,
};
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
    /// A refinement that moves the estimate farther than this (m) is rejected as a divergence.
    pub max_shift_m: f64,
    /// … or rotates it more than this (rad).
    pub max_rotation_rad: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            model_units: MeshUnits::Millimetres,
            gates_m: vec![0.02, 0.01, 0.005],
            margin_px: 12,
            max_points: 4000,
            min_inliers: 50,
            max_shift_m: 0.05,
            max_rotation_rad: 30f64.to_radians(),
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

struct Model {
    mesh: Mesh,
    sdf: MeshSdf,
}

/// Errors that stop the whole run (the estimates or camera file cannot be read, or the output
/// cannot be written). Per-estimate problems are [`Skipped`] instead.
#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    /// A BOP file problem.
    #[error(transparent)]
    Bop(#[from] crate::bop_io::BopError),
    /// The output could not be written.
    #[error("{path}: cannot write output: {source}")]
    Output {
        /// Output path.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
}

/// Finds `obj_{id:06}.ply` or `.obj` in `models_dir`.
pub fn model_path(models_dir: &Path, obj_id: u32) -> Option<PathBuf> {
    ["ply", "obj"]
        .iter()
        .map(|ext| models_dir.join(format!("obj_{obj_id:06}.{ext}")))
        .find(|p| p.is_file())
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
    let file = std::fs::File::create(out).map_err(|source| RefineError::Output {
        path: out.to_owned(),
        source,
    })?;
    write_estimates(std::io::BufWriter::new(file), &rows).map_err(|source| {
        RefineError::Output {
            path: out.to_owned(),
            source,
        }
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
    let points = roi_points(model, &init, cam, depth, opts);
    if points.len() < opts.min_inliers {
        return Err(format!(
            "{est_name}:{}: only {} depth points near the estimate",
            est.line,
            points.len()
        ));
    }
    let r = solve_lm_schedule(
        &model.sdf,
        &init,
        &points,
        &LmOptions::default(),
        &opts.gates_m,
    );
    if r.inliers < opts.min_inliers {
        return Err(format!(
            "{est_name}:{}: only {} depth points within {} m of the model",
            est.line,
            r.inliers,
            opts.gates_m.last().copied().unwrap_or(0.0)
        ));
    }
    if translation_distance(&r.pose, &init) > opts.max_shift_m
        || rotation_angle_between(&r.pose, &init) > opts.max_rotation_rad
    {
        return Err(format!("{est_name}:{}: refinement diverged (moved more than {} m or {:.0}°); kept the estimate", est.line, opts.max_shift_m, opts.max_rotation_rad.to_degrees()));
    }
    Ok(r.pose)
}

fn load_model(models_dir: &Path, obj_id: u32, units: MeshUnits) -> Result<Model, String> {
    let path = model_path(models_dir, obj_id).ok_or_else(|| {
        format!(
            "no model obj_{obj_id:06}.ply or .obj in {}",
            models_dir.display()
        )
    })?;
    let (mesh, _repair) = load_mesh_repaired(&path, units).map_err(|e| e.to_string())?;
    let sdf = MeshSdf::new(&mesh, &path.display().to_string()).map_err(|e| e.to_string())?;
    Ok(Model { mesh, sdf })
}

/// Depth points (camera frame, m) in the rendered model's bounding box plus a margin, within
/// the model's rendered depth range ± the coarsest gate, evenly subsampled to the budget.
fn roi_points(
    model: &Model,
    pose: &Pose,
    cam: &SceneCamera,
    depth: &DepthImage,
    opts: &RefineOptions,
) -> Vec<Vec3> {
    let intrinsics = Intrinsics {
        width: depth.width,
        height: depth.height,
        fx: cam.fx,
        fy: cam.fy,
        cx: cam.cx,
        cy: cam.cy,
    };
    let camera = Camera {
        serial: String::new(),
        intrinsics,
        pose: Pose::identity(),
    };
    let mut rendered = RenderedDepth::empty(depth.width, depth.height);
    let item = RenderItem {
        vertices: model.mesh.vertices(),
        faces: model.mesh.faces(),
        pose: *pose,
    };
    if render_depth(&camera, &[item], &mut rendered) == 0 {
        return Vec::new();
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
            pts.push(intrinsics.back_project(f64::from(u), f64::from(v), z));
        }
    }
    if pts.len() > opts.max_points {
        let step = pts.len().div_ceil(opts.max_points);
        pts = pts.into_iter().step_by(step).collect();
    }
    pts
}
