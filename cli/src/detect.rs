//! `dexrig detect`: 6D poses of known objects found from depth alone on a BOP scene
//! (`scene_camera.json`, `depth/`), written as a BOP results CSV that `dexrig refine
//! --estimates` reads as it is.
//!
//! The objects to find come from a BOP `test_targets` file, or by default from the object ids
//! of the scene's `scene_gt.json` (its ids only, as BOP's targets give them: the poses are
//! never read). Each image's depth becomes one [`DetectScene`] (the camera frame is the world
//! frame); the image's targets are detected in it together by
//! [`dexrig_fit::detect::detect_objects`] (no depth explains two objects), and up to
//! `inst_count` scored rows are written per target, best first.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use dexrig_fit::detect::scene::SceneOptions;
use dexrig_fit::detect::{
    detect_objects, DetectParams, DetectScene, PpfModel, Target as DetectTarget,
};
use dexrig_fit::freespace::DepthView;
use dexrig_fit::math::rotation_row_major;
use dexrig_fit::mesh::MeshUnits;
use dexrig_fit::sdf::MeshSdf;
use dexrig_ipc_schema::stats::Quantiles;

use crate::bop_io::{
    depth_png_path, read_depth_png, read_scene_camera, read_scene_gt_targets, read_targets,
    scene_camera_path, write_estimates, BopError, Estimate, Target,
};

/// What `dexrig detect` is asked to do.
#[derive(Debug, Clone)]
pub struct DetectOptions {
    /// The BOP scene folder.
    pub scene_dir: PathBuf,
    /// The models folder (`obj_{id:06}.ply|obj`, or YCB scans by name).
    pub models: PathBuf,
    /// Units of the model files.
    pub model_units: MeshUnits,
    /// A BOP `test_targets` file; `None`: the object ids of `scene_gt.json`.
    pub targets: Option<PathBuf>,
    /// Detector parameters.
    pub params: DetectParams,
}

/// One target's outcome.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TargetReport {
    /// Image.
    pub im_id: u32,
    /// Object.
    pub obj_id: u32,
    /// Rows written for it.
    pub rows: usize,
    /// The best row's score (0 when none).
    pub best_score: f64,
    /// Why nothing was found, when nothing was.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// What `dexrig detect` did (`--json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct DetectSummary {
    /// Images read.
    pub images: usize,
    /// Targets asked for.
    pub targets: usize,
    /// Targets with at least one detection.
    pub found: usize,
    /// Rows written.
    pub rows: usize,
    /// Detection time per image (s): the `time` column.
    pub image_s: Quantiles,
    /// Model tables built, and the time it took (s).
    pub models_built: usize,
    /// See `models_built`.
    pub model_build_s: f64,
    /// Per target.
    pub per_target: Vec<TargetReport>,
    /// The output file.
    pub out: String,
}

/// Why `dexrig detect` stopped.
#[derive(Debug, thiserror::Error)]
pub enum DetectCmdError {
    /// A BOP file.
    #[error(transparent)]
    Bop(#[from] BopError),
    /// No targets.
    #[error("{0}: no targets to detect")]
    NoTargets(String),
    /// The output.
    #[error("{path}: cannot write output: {cause}")]
    Output {
        /// The file.
        path: PathBuf,
        /// Why.
        cause: std::io::Error,
    },
    /// A bad parameter.
    #[error(transparent)]
    Params(#[from] dexrig_fit::detect::DetectError),
}

struct Model {
    ppf: PpfModel,
    sdf: MeshSdf,
}

/// The scene id: the folder's name when it is a number (BOP's layout), else the targets' one
/// scene id, else 0.
fn scene_id(scene_dir: &Path, targets: &[Target]) -> u32 {
    let name = scene_dir
        .canonicalize()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_default();
    if let Ok(n) = name.parse() {
        return n;
    }
    let ids: std::collections::BTreeSet<u32> = targets.iter().filter_map(|t| t.scene_id).collect();
    if ids.len() == 1 {
        ids.into_iter().next().unwrap_or(0)
    } else {
        0
    }
}

/// Runs the detection and writes the rows to `out` (already checked by the output rule).
///
/// # Errors
/// A file that stops everything (the camera file, the targets), or the output. A target whose
/// model or depth cannot be read is reported in its [`TargetReport`] and the rest go on.
pub fn run(opts: &DetectOptions, out: &Path) -> Result<DetectSummary, DetectCmdError> {
    opts.params.validate()?;
    let cameras = read_scene_camera(&scene_camera_path(&opts.scene_dir))?;
    let (targets, from) = match &opts.targets {
        Some(t) => (read_targets(t)?, t.display().to_string()),
        None => {
            let p = opts.scene_dir.join("scene_gt.json");
            (read_scene_gt_targets(&p)?, p.display().to_string())
        }
    };
    let sid = scene_id(&opts.scene_dir, &targets);
    // Only this scene's targets (a targets file covers a whole dataset).
    let targets: Vec<Target> = targets
        .into_iter()
        .filter(|t| t.scene_id.is_none_or(|s| s == sid))
        .collect();
    if targets.is_empty() {
        return Err(DetectCmdError::NoTargets(from));
    }
    let mut by_image: BTreeMap<u32, Vec<Target>> = BTreeMap::new();
    for t in &targets {
        by_image.entry(t.im_id).or_default().push(*t);
    }
    let mut models: BTreeMap<u32, Result<Model, String>> = BTreeMap::new();
    let mut build_s = 0.0;
    let mut rows: Vec<Estimate> = Vec::new();
    let mut reports = Vec::new();
    let mut image_s = Vec::new();
    let mut images = 0;
    for (im_id, ts) in &by_image {
        let fail_all = |reports: &mut Vec<TargetReport>, why: String| {
            for t in ts {
                reports.push(TargetReport {
                    im_id: *im_id,
                    obj_id: t.obj_id,
                    rows: 0,
                    best_score: 0.0,
                    error: Some(why.clone()),
                });
            }
        };
        let Some(cam) = cameras.get(im_id) else {
            fail_all(
                &mut reports,
                format!(
                    "image {im_id} has no entry in {}",
                    scene_camera_path(&opts.scene_dir).display()
                ),
            );
            continue;
        };
        let depth = match read_depth_png(&depth_png_path(&opts.scene_dir, *im_id)) {
            Ok(d) => d,
            Err(e) => {
                fail_all(&mut reports, e.to_string());
                continue;
            }
        };
        images += 1;
        let started = Instant::now();
        let camera = crate::refine::bop_pinhole(cam, depth.width, depth.height);
        let views = [DepthView {
            camera: &camera,
            depth: &depth.data,
            stride_px: depth.width as usize,
            unit_m: cam.depth_scale_mm / 1000.0,
        }];
        let mut scene = DetectScene::from_views(&views, &SceneOptions::default());
        let first_row = rows.len();
        let build_before = build_s;
        // The models first (built once, not in the image's time), then every target of the
        // image detected together, so no depth explains two objects.
        let mut wanted: Vec<(&Target, &Model)> = Vec::new();
        for t in ts {
            let model = models.entry(t.obj_id).or_insert_with(|| {
                let b = Instant::now();
                let m = crate::refine::load_model(&opts.models, t.obj_id, opts.model_units)
                    .and_then(|m| {
                        let name = format!("obj {}", t.obj_id);
                        let ppf = PpfModel::build(&m.mesh, &name, &opts.params)
                            .map_err(|e| e.to_string())?;
                        Ok(Model { ppf, sdf: m.sdf })
                    });
                build_s += b.elapsed().as_secs_f64();
                m
            });
            if let Err(e) = model {
                reports.push(TargetReport {
                    im_id: *im_id,
                    obj_id: t.obj_id,
                    rows: 0,
                    best_score: 0.0,
                    error: Some(format!("field 'obj_id': {e}")),
                });
            }
        }
        for t in ts {
            if let Some(Ok(m)) = models.get(&t.obj_id) {
                wanted.push((t, m));
            }
        }
        let targets_here: Vec<DetectTarget<'_>> = wanted
            .iter()
            .map(|(t, m)| DetectTarget {
                model: &m.ppf,
                sdf: &m.sdf,
                instances: t.inst_count as usize,
            })
            .collect();
        let found_all = detect_objects(&targets_here, &mut scene, &opts.params);
        for ((t, _), found) in wanted.iter().zip(&found_all) {
            for d in found {
                let tm = d.pose.translation.vector * 1000.0;
                rows.push(Estimate {
                    scene_id: sid,
                    im_id: *im_id,
                    obj_id: t.obj_id,
                    score: d.score,
                    r: rotation_row_major(&d.pose),
                    t_mm: [tm.x, tm.y, tm.z],
                    time_s: -1.0,
                    line: 0,
                });
            }
            reports.push(TargetReport {
                im_id: *im_id,
                obj_id: t.obj_id,
                rows: found.len(),
                best_score: found.first().map_or(0.0, |d| d.score),
                error: found
                    .is_empty()
                    .then(|| "no hypothesis passed verification".to_string()),
            });
        }
        // Model tables are built once per model, before the first image that needs them,
        // and are not part of an image's time (the daemon builds them before READY).
        let secs = (started.elapsed().as_secs_f64() - (build_s - build_before)).max(0.0);
        image_s.push(secs);
        for r in &mut rows[first_row..] {
            r.time_s = secs;
        }
    }
    let file = std::fs::File::create(out).map_err(|cause| DetectCmdError::Output {
        path: out.to_owned(),
        cause,
    })?;
    write_estimates(std::io::BufWriter::new(file), &rows).map_err(|cause| {
        DetectCmdError::Output {
            path: out.to_owned(),
            cause,
        }
    })?;
    Ok(DetectSummary {
        images,
        targets: targets.len(),
        found: reports.iter().filter(|r| r.rows > 0).count(),
        rows: rows.len(),
        image_s: Quantiles::of(&image_s),
        models_built: models.values().filter(|m| m.is_ok()).count(),
        model_build_s: build_s,
        per_target: reports,
        out: out.display().to_string(),
    })
}
