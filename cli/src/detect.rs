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
    scene_camera_path, write_estimates, BopError, DepthImage, Estimate, SceneCamera, Target,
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

/// What the detection gathers over the images of the scene.
#[derive(Default)]
struct Detected {
    /// Per object id: its model, or why it could not be built (built once, when first needed).
    models: BTreeMap<u32, Result<Model, String>>,
    /// Time spent building models (s).
    build_s: f64,
    /// The rows to write.
    rows: Vec<Estimate>,
    /// Per target.
    reports: Vec<TargetReport>,
    /// Detection time per image read (s).
    image_s: Vec<f64>,
    /// Images read.
    images: usize,
}

impl Detected {
    /// Every target `ts` of image `im_id` failed for `why`.
    fn fail_all(&mut self, im_id: u32, ts: &[Target], why: &str) {
        for t in ts {
            self.reports.push(TargetReport {
                im_id,
                obj_id: t.obj_id,
                rows: 0,
                best_score: 0.0,
                error: Some(why.to_owned()),
            });
        }
    }

    /// The models of the targets `ts` of image `im_id` not built yet, built (a model that
    /// cannot be built reported with each of its targets).
    fn build_models(&mut self, opts: &DetectOptions, im_id: u32, ts: &[Target]) {
        for t in ts {
            let build_s = &mut self.build_s;
            let model = self.models.entry(t.obj_id).or_insert_with(|| {
                let b = Instant::now();
                let m = crate::refine::load_model(&opts.models, t.obj_id, opts.model_units)
                    .and_then(|m| {
                        let name = format!("obj {}", t.obj_id);
                        let ppf = PpfModel::build(&m.mesh, &name, &opts.params)
                            .map_err(|e| e.to_string())?;
                        Ok(Model { ppf, sdf: m.sdf })
                    });
                *build_s += b.elapsed().as_secs_f64();
                m
            });
            if let Err(e) = model {
                self.reports.push(TargetReport {
                    im_id,
                    obj_id: t.obj_id,
                    rows: 0,
                    best_score: 0.0,
                    error: Some(format!("field 'obj_id': {e}")),
                });
            }
        }
    }

    /// Image `im_id` of scene `sid`: its targets `ts` detected together in its `depth` seen
    /// by `cam` (the models first, built once, not in the image's time), so no depth explains
    /// two objects; their rows and reports, and the image's time.
    fn image(
        &mut self,
        opts: &DetectOptions,
        sid: u32,
        im_id: u32,
        ts: &[Target],
        cam: &SceneCamera,
        depth: &DepthImage,
    ) {
        self.images += 1;
        let started = Instant::now();
        let camera = crate::refine::bop_pinhole(cam, depth.width, depth.height);
        let views = [DepthView {
            camera: &camera,
            depth: &depth.data,
            stride_px: depth.width as usize,
            unit_m: cam.depth_scale_mm / 1000.0,
        }];
        let mut scene = DetectScene::from_views(&views, &SceneOptions::default());
        let first_row = self.rows.len();
        let build_before = self.build_s;
        // The models first (built once, not in the image's time), then every target of the
        // image detected together, so no depth explains two objects.
        self.build_models(opts, im_id, ts);
        let mut wanted: Vec<(&Target, &Model)> = Vec::new();
        for t in ts {
            if let Some(Ok(m)) = self.models.get(&t.obj_id) {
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
                self.rows.push(Estimate {
                    scene_id: sid,
                    im_id,
                    obj_id: t.obj_id,
                    score: d.score,
                    r: rotation_row_major(&d.pose),
                    t_mm: [tm.x, tm.y, tm.z],
                    time_s: -1.0,
                    line: 0,
                });
            }
            self.reports.push(TargetReport {
                im_id,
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
        let secs = (started.elapsed().as_secs_f64() - (self.build_s - build_before)).max(0.0);
        self.image_s.push(secs);
        for r in &mut self.rows[first_row..] {
            r.time_s = secs;
        }
    }
}

/// The rows written to `out` as a BOP results CSV.
fn write_rows(out: &Path, rows: &[Estimate]) -> Result<(), DetectCmdError> {
    let file = std::fs::File::create(out).map_err(|cause| DetectCmdError::Output {
        path: out.to_owned(),
        cause,
    })?;
    write_estimates(std::io::BufWriter::new(file), rows).map_err(|cause| DetectCmdError::Output {
        path: out.to_owned(),
        cause,
    })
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
    let mut d = Detected::default();
    for (im_id, ts) in &by_image {
        let Some(cam) = cameras.get(im_id) else {
            let why = format!(
                "image {im_id} has no entry in {}",
                scene_camera_path(&opts.scene_dir).display()
            );
            d.fail_all(*im_id, ts, &why);
            continue;
        };
        let depth = match read_depth_png(&depth_png_path(&opts.scene_dir, *im_id)) {
            Ok(depth) => depth,
            Err(e) => {
                d.fail_all(*im_id, ts, &e.to_string());
                continue;
            }
        };
        d.image(opts, sid, *im_id, ts, cam, &depth);
    }
    write_rows(out, &d.rows)?;
    Ok(DetectSummary {
        images: d.images,
        targets: targets.len(),
        found: d.reports.iter().filter(|r| r.rows > 0).count(),
        rows: d.rows.len(),
        image_s: Quantiles::of(&d.image_s),
        models_built: d.models.values().filter(|m| m.is_ok()).count(),
        model_build_s: d.build_s,
        per_target: d.reports,
        out: out.display().to_string(),
    })
}

/// The command's arguments.
#[derive(clap::Args, Debug)]
pub struct DetectArgs {
    /// BOP scene folder: scene_camera.json, depth/{im_id:06d}.png (and scene_gt.json for the
    /// default targets).
    #[arg(long)]
    pub scene_dir: PathBuf,
    /// Folder with obj_{obj_id:06d}.ply or .obj models (or the YCB scans by name).
    #[arg(long)]
    pub models: PathBuf,
    /// Units of the model files: mm (BOP) or m.
    #[arg(long, default_value = "mm")]
    pub model_units: MeshUnits,
    /// The objects to find, BOP test_targets JSON; default: the object ids (only) of the
    /// scene's scene_gt.json.
    #[arg(long)]
    pub targets: Option<PathBuf>,
    /// Output, BOP results CSV: scene_id,im_id,obj_id,score,R,t,time (t in mm, in the frame
    /// of the given meshes; time: the image's detection time, s).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Worker threads, 1–256 (results do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = crate::flag::threads)]
    pub threads: usize,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
}

/// Runs `dexrig detect` on `--threads` workers: SIGINT, SIGTERM and SIGHUP remove the
/// unfinished output; the summary (as JSON with `--json`); exit status 1 when a target was
/// not found.
///
/// # Errors
/// The output may not be written there, or as [`run`].
pub fn command(a: DetectArgs) -> anyhow::Result<std::process::ExitCode> {
    crate::cmd::remove_outputs_on_stop("detect")?;
    let scene_camera = a.scene_dir.join("scene_camera.json");
    let scene_gt = a.scene_dir.join("scene_gt.json");
    let mut inputs: Vec<&Path> = vec![&scene_camera, &scene_gt];
    if let Some(t) = &a.targets {
        inputs.push(t);
    }
    let out = crate::cmd::output(&a.out, a.force, &inputs)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.max(1))
        .build()?;
    let opts = DetectOptions {
        scene_dir: a.scene_dir.clone(),
        models: a.models.clone(),
        model_units: a.model_units,
        targets: a.targets.clone(),
        params: Default::default(),
    };
    let tmp = out.temp_path().to_path_buf();
    let mut s = pool.install(|| run(&opts, &tmp))?;
    out.commit()?;
    s.out = a.out.display().to_string();
    crate::cmd::report(&s, a.json, |s| print(s, &a.out))?;
    if s.found < s.targets {
        return Ok(std::process::ExitCode::from(1));
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// The summary for a person: a line per target (a warning for each not found), then the
/// totals.
fn print(s: &DetectSummary, out: &Path) {
    for t in &s.per_target {
        match &t.error {
            Some(e) => eprintln!("warning: image {} object {}: {e}", t.im_id, t.obj_id),
            None => println!(
                "image {} object {}: {} rows, best score {:.3}",
                t.im_id, t.obj_id, t.rows, t.best_score
            ),
        }
    }
    println!(
        "found {} of {} targets in {} images ({} rows; {:.2} s per image, median) -> {}",
        s.found,
        s.targets,
        s.images,
        s.rows,
        s.image_s.p50,
        out.display()
    );
}
