//! `dexrig bench detect`: the global detector ([`dexrig_fit::detect`], what `dexrig detect`
//! runs) measured where the truth is known, never on the model it fits alone:
//! - **real**: the real YCB-Video frame `real/ycbv-000629` of the data folder (3 objects; its
//!   truth read only to score): detection, `dexrig refine`'s refinement of the detection, and
//!   refinement trials started 2 cm / 10° off the truth;
//! - **generated**: table-top scenes of YCB scans placed by the sim's `resting` and `random`
//!   placements (lying, touching, leaning; `dexrig_sim::placement`), seen by one D415-like
//!   camera 0.75 m away at 50° with stereo noise and edge artefacts; every object detected,
//!   and refinement trials of every object in its placed pose.
//!
//! An object is *found* when its best-scored detection is within 10 % of its diameter (ADD-S),
//! BOP's usual recall threshold.

use std::collections::BTreeMap;
use std::time::Instant;

use dexrig_fit::camera::Intrinsics;
use dexrig_fit::detect::scene::SceneOptions;
use dexrig_fit::detect::{detect_objects, DetectParams, DetectScene, Detection, PpfModel, Target};
use dexrig_fit::freespace::DepthView;
use dexrig_fit::math::{pose_from_rt, Pose, Vec3};
use dexrig_fit::mesh::shapes::box_mesh;
use dexrig_fit::mesh::{load_mesh_repaired, Mesh, MeshUnits};
use dexrig_fit::metrics::add_s;
use dexrig_fit::render::{render_depth, DepthImage as Rendered, RenderItem};
use dexrig_ipc_schema::stats::Quantiles;
use dexrig_sim::noise::{D415Noise, Rng};
use dexrig_sim::placement::{place, ObjectsPose, Placement, TableObject};

use crate::bop_io::{DepthImage, SceneCamera};
use crate::refine::{refine_estimate, RefineModel, RefineOptions};

/// The YCB scans of the generated scenes: a box, a bottle, the drill, the bowl (concave), the
/// marker (thin) and a can (symmetric).
pub const OBJECTS: [&str; 6] = [
    "003_cracker_box",
    "006_mustard_bottle",
    "035_power_drill",
    "024_bowl",
    "040_large_marker",
    "002_master_chef_can",
];

/// Their nominal places on the table (m, table frame), before the placement's shift.
const NOMINAL: [(f64, f64); 6] = [
    (-0.17, 0.08),
    (0.0, 0.1),
    (0.17, 0.08),
    (-0.17, -0.1),
    (0.0, -0.08),
    (0.17, -0.1),
];

/// PNG depth units (mm per raw unit), as YCB-Video.
const DEPTH_SCALE_MM: f64 = 0.1;

/// What to run.
#[derive(Debug, Clone)]
pub struct DetectBenchOptions {
    /// Generated scenes per placement mode.
    pub seeds: u64,
    /// Refinement trials per object and scene.
    pub trials: usize,
    /// Detector settings.
    pub params: DetectParams,
}

/// One object in one scene.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ObjectResult {
    /// The scene: `real/ycbv-000629`, or `resting`/`random` and the seed.
    pub scene: String,
    /// The object.
    pub object: String,
    /// ADD-S of the best-scored detection (mm; absent when nothing was detected).
    pub detect_add_s_mm: Option<f64>,
    /// Whether that is within 10 % of the diameter.
    pub found: bool,
    /// ADD-S after `dexrig refine`'s refinement of the detection (mm).
    pub refined_add_s_mm: Option<f64>,
    /// The object's diameter (mm).
    pub diameter_mm: f64,
    /// Refinement trials from 2 cm / 10° off: within 5 mm ADD-S.
    pub refine_within_5mm: usize,
    /// Of the trials, those `refine` rejected as diverged.
    pub refine_diverged: usize,
    /// Trials.
    pub refine_trials: usize,
    /// Pixels of the object the camera sees (generated scenes; not hidden by another object
    /// or out of the image).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub visible_px: Option<usize>,
}

/// The report (`--json` keys).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct DetectBenchReport {
    /// Per object and scene.
    pub objects: Vec<ObjectResult>,
    /// Per group (`real`, `resting`, `random`): objects found / objects.
    pub found: BTreeMap<String, [usize; 2]>,
    /// Per group: refinement trials within 5 mm / trials.
    pub refine_within_5mm: BTreeMap<String, [usize; 2]>,
    /// Detection time per image (s), all objects of the image, model tables excluded.
    pub image_s: BTreeMap<String, Quantiles>,
    /// Model table build time per object (s).
    pub model_build_s: Quantiles,
    /// Rayon threads.
    pub threads: usize,
}

struct Obj {
    name: String,
    mesh: Mesh,
    refine: RefineModel,
    ppf: PpfModel,
}

fn load(data: &std::path::Path, name: &str, params: &DetectParams) -> anyhow::Result<(Obj, f64)> {
    let path = data.join("ycb").join(format!("{name}.obj"));
    let (mesh, _) = load_mesh_repaired(&path, MeshUnits::Metres)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let t = Instant::now();
    let ppf = PpfModel::build(&mesh, name, params)?;
    let build = t.elapsed().as_secs_f64();
    let refine = RefineModel::new(mesh.clone(), name)?;
    Ok((
        Obj {
            name: name.to_owned(),
            mesh,
            refine,
            ppf,
        },
        build,
    ))
}

/// Scores the best of `obj`'s detections and its refinement against `truth`
/// (`T_camera_object`).
fn score(
    scene_name: &str,
    obj: &Obj,
    truth: &Pose,
    found: &[Detection],
    cam: &SceneCamera,
    depth: &DepthImage,
) -> ObjectResult {
    let sdf = &obj.refine.sdf;
    let best = found.iter().max_by(|a, b| a.score.total_cmp(&b.score));
    let diameter = obj.mesh.diameter();
    let opts = RefineOptions::default();
    let det = best.map(|d| add_s(sdf, &d.pose, truth));
    let refined = best.map(|d| {
        let p = refine_estimate(&obj.refine, &d.pose, cam, depth, &opts).unwrap_or(d.pose);
        add_s(sdf, &p, truth)
    });
    ObjectResult {
        scene: scene_name.to_owned(),
        object: obj.name.clone(),
        detect_add_s_mm: det.map(|e| e * 1e3),
        found: det.is_some_and(|e| e < 0.1 * diameter),
        refined_add_s_mm: refined.map(|e| e * 1e3),
        diameter_mm: diameter * 1e3,
        refine_within_5mm: 0,
        refine_diverged: 0,
        refine_trials: 0,
        visible_px: None,
    }
}

/// Detects `names` together in `scene` ([`detect_objects`]): per name, its detections.
fn detect_all(
    names: &[&str],
    objs: &BTreeMap<String, Obj>,
    scene: &mut DetectScene<'_>,
    params: &DetectParams,
) -> Vec<Vec<Detection>> {
    let targets: Vec<Target<'_>> = names
        .iter()
        .map(|n| Target {
            model: &objs[*n].ppf,
            sdf: &objs[*n].refine.sdf,
            instances: 1,
        })
        .collect();
    detect_objects(&targets, scene, params)
}

/// `trials` refinements of `obj` from 2 cm / 10° off `truth`: (within 5 mm, diverged).
fn refine_trials(
    obj: &Obj,
    truth: &Pose,
    cam: &SceneCamera,
    depth: &DepthImage,
    trials: usize,
    rng: &mut Rng,
) -> (usize, usize) {
    let sdf = &obj.refine.sdf;
    let opts = RefineOptions::default();
    let (mut within, mut diverged) = (0, 0);
    for _ in 0..trials {
        let dir = rng.unit_vector();
        let axis = rng.unit_vector();
        let init = Pose::from_parts(
            nalgebra::Translation3::from(truth.translation.vector + dir * 0.02),
            nalgebra::UnitQuaternion::from_scaled_axis(axis * 10f64.to_radians()) * truth.rotation,
        );
        match refine_estimate(&obj.refine, &init, cam, depth, &opts) {
            Ok(p) if add_s(sdf, &p, truth) < 0.005 => within += 1,
            Ok(_) => {}
            Err(crate::refine::NotRefined::Diverged) => diverged += 1,
            Err(_) => {}
        }
    }
    (within, diverged)
}

/// `T_camera_table`: the table 0.75 m along the optical axis, seen from 50° above it.
fn table_pose() -> Pose {
    Pose::new(
        Vec3::new(0.0, 0.0, 0.75),
        Vec3::new((180f64 - 50.0).to_radians(), 0.0, 0.0),
    )
}

/// The benchmark as it runs: the models loaded so far (by name) and their build times, the
/// detection times per scene kind, the trials' random numbers and the report.
struct Bench<'a> {
    o: &'a DetectBenchOptions,
    /// The data folder (holds `ycb/`).
    data: std::path::PathBuf,
    objs: BTreeMap<String, Obj>,
    builds: Vec<f64>,
    times: BTreeMap<String, Vec<f64>>,
    rng: Rng,
    report: DetectBenchReport,
}

/// The ground truth of image 629 of the real frame's `scene_gt.json`: (object name,
/// `T_camera_object`) per object.
fn real_truths(real: &std::path::Path) -> anyhow::Result<Vec<(String, Pose)>> {
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(real.join("scene_gt.json"))?)?;
    let mut truths = Vec::new();
    for g in gt["629"].as_array().into_iter().flatten() {
        let name = g["obj_name"].as_str().unwrap_or_default().to_owned();
        let num = |k: &str| -> Vec<f64> {
            g[k].as_array()
                .into_iter()
                .flatten()
                .filter_map(serde_json::Value::as_f64)
                .collect()
        };
        let (r, t) = (num("cam_R_m2c"), num("cam_t_m2c"));
        let (Ok(r), true) = (<[f64; 9]>::try_from(r), t.len() == 3) else {
            anyhow::bail!("{}: a malformed ground-truth entry", real.display());
        };
        truths.push((
            name,
            pose_from_rt(&r, &(Vec3::new(t[0], t[1], t[2]) / 1000.0)),
        ));
    }
    Ok(truths)
}

impl Bench<'_> {
    /// Loads the model of `name`, unless it is loaded.
    fn get(&mut self, name: &str) -> anyhow::Result<()> {
        if !self.objs.contains_key(name) {
            let (obj, b) = load(&self.data, name, &self.o.params)?;
            self.builds.push(b);
            self.objs.insert(name.to_owned(), obj);
        }
        Ok(())
    }

    /// `names` detected together in one image's `depth` (raw units of `unit_m`) seen by
    /// `camera`: per name, its detections; and the time (s), model tables excluded.
    fn detect_timed(
        &self,
        names: &[&str],
        camera: &dexrig_fit::camera::Camera,
        depth: &DepthImage,
        unit_m: f64,
    ) -> (Vec<Vec<Detection>>, f64) {
        let views = [DepthView {
            camera,
            depth: &depth.data,
            stride_px: depth.width as usize,
            unit_m,
        }];
        let t0 = Instant::now();
        let mut scene = DetectScene::from_views(&views, &SceneOptions::default());
        let found = detect_all(names, &self.objs, &mut scene, &self.o.params);
        (found, t0.elapsed().as_secs_f64())
    }

    /// `name`'s detections `found` in `scene_name` scored against `truth` ([`score`]), with
    /// its refinement trials (untimed).
    fn scored(
        &mut self,
        scene_name: &str,
        name: &str,
        truth: &Pose,
        found: &[Detection],
        cam: &SceneCamera,
        depth: &DepthImage,
    ) -> ObjectResult {
        let obj = &self.objs[name];
        let r = score(scene_name, obj, truth, found, cam, depth);
        // The trials apart, untimed.
        let (within, diverged) =
            refine_trials(obj, truth, cam, depth, self.o.trials, &mut self.rng);
        ObjectResult {
            refine_within_5mm: within,
            refine_diverged: diverged,
            refine_trials: self.o.trials,
            ..r
        }
    }

    /// The real frame (YCB-Video 000629, image 629), when the data folder has it (it must
    /// under `CI=true`).
    fn real_frame(&mut self) -> anyhow::Result<()> {
        let real = self.data.join("real/ycbv-000629");
        if !real.join("scene_camera.json").is_file() {
            if std::env::var("CI").as_deref() == Ok("true") {
                anyhow::bail!("CI=true but no real/ycbv-000629 in the data folder");
            }
            return Ok(());
        }
        let cams = crate::bop_io::read_scene_camera(&real.join("scene_camera.json"))?;
        let cam = *cams
            .get(&629)
            .ok_or_else(|| anyhow::anyhow!("{}: no image 629", real.display()))?;
        let depth = crate::bop_io::read_depth_png(&crate::bop_io::depth_png_path(&real, 629))?;
        let truths = real_truths(&real)?;
        let camera = crate::refine::bop_pinhole(&cam, depth.width, depth.height);
        for (name, _) in &truths {
            self.get(name)?;
        }
        let names: Vec<&str> = truths.iter().map(|(n, _)| n.as_str()).collect();
        let (found, det_s) =
            self.detect_timed(&names, &camera, &depth, cam.depth_scale_mm / 1000.0);
        for ((name, truth), f) in truths.iter().zip(&found) {
            let r = self.scored("real/ycbv-000629", name, truth, f, &cam, &depth);
            self.report.objects.push(r);
        }
        self.times.entry("real".into()).or_default().push(det_s);
        Ok(())
    }

    /// A generated scene of [`OBJECTS`] on a table placed by `mode` and `seed`, rendered by
    /// `camera` with D415 noise (edge artefacts too): each object's place (`T_table_object`),
    /// `T_camera_table`, the depth in PNG units and each object's visible pixels.
    fn render_generated(
        &self,
        mode: ObjectsPose,
        seed: u64,
        k: &Intrinsics,
        camera: &dexrig_fit::camera::Camera,
        table: &Mesh,
    ) -> anyhow::Result<(Vec<Pose>, Pose, DepthImage, Vec<usize>)> {
        let objs = &self.objs;
        let table_objs: Vec<TableObject<'_>> = OBJECTS
            .iter()
            .zip(NOMINAL)
            .map(|(n, (x, y))| {
                let m = &objs[*n].mesh;
                let zmin = m.bounds().0.z;
                TableObject {
                    mesh: m,
                    upright: Pose::translation(x, y, -zmin),
                }
            })
            .collect();
        let placed = place(&table_objs, &[], Placement { mode, seed })?;
        let tp = table_pose();
        let mut items = vec![RenderItem {
            vertices: table.vertices(),
            faces: table.faces(),
            pose: tp * Pose::translation(0.0, 0.0, -0.01),
        }];
        for (n, (p, _)) in OBJECTS.iter().zip(&placed) {
            let m = &objs[*n].mesh;
            items.push(RenderItem {
                vertices: m.vertices(),
                faces: m.faces(),
                pose: tp * p,
            });
        }
        let mut img = Rendered::empty(k.width, k.height);
        render_depth(camera, &items, &mut img);
        let mut alone = Rendered::empty(k.width, k.height);
        let visible: Vec<usize> = (1..items.len())
            .map(|i| {
                render_depth(camera, &items[i..=i], &mut alone);
                alone
                    .data
                    .iter()
                    .zip(&img.data)
                    .filter(|(a, s)| **a > 0.0 && (**a - **s).abs() < 1e-4)
                    .count()
            })
            .collect();
        let mut nrng = Rng::new(seed.wrapping_mul(7919).wrapping_add(mode as u64));
        D415Noise {
            edges: D415Noise::with_edge_artifacts().edges,
            ..D415Noise::default()
        }
        .apply(&mut img, k.fx, &mut nrng);
        let depth = crate::bench_refine::to_png_units(&img, DEPTH_SCALE_MM);
        let placed = placed.into_iter().map(|(p, _)| p).collect();
        Ok((placed, tp, depth, visible))
    }

    /// One generated scene ([`Bench::render_generated`]): its objects detected together,
    /// each scored, with its refinement trials and visible pixels.
    fn generated(
        &mut self,
        mode: ObjectsPose,
        seed: u64,
        k: &Intrinsics,
        cam: &SceneCamera,
        camera: &dexrig_fit::camera::Camera,
        table: &Mesh,
    ) -> anyhow::Result<()> {
        let (placed, tp, depth, visible) = self.render_generated(mode, seed, k, camera, table)?;
        let (found, det_s) = self.detect_timed(&OBJECTS, camera, &depth, DEPTH_SCALE_MM / 1000.0);
        let scene_name = format!("{}/{seed}", mode.name());
        for (i, ((n, p), f)) in OBJECTS.iter().zip(&placed).zip(&found).enumerate() {
            let truth = tp * p;
            let r = self.scored(&scene_name, n, &truth, f, cam, &depth);
            self.report.objects.push(ObjectResult {
                visible_px: Some(visible[i]),
                ..r
            });
        }
        self.times
            .entry(mode.name().into())
            .or_default()
            .push(det_s);
        Ok(())
    }
}

/// Runs the benchmark.
///
/// # Errors
/// No data folder with `ycb/` (and, under `CI=true`, `real/ycbv-000629`), or a mesh that
/// cannot be loaded.
pub fn run(o: &DetectBenchOptions) -> anyhow::Result<DetectBenchReport> {
    let data = dexrig_sim::scene::data_dir()
        .filter(|d| d.join("ycb").is_dir())
        .ok_or_else(|| {
            anyhow::anyhow!("no YCB meshes in $DEXRIG_DATA/ycb or ../shared/data/ycb")
        })?;
    let mut b = Bench {
        o,
        data,
        objs: BTreeMap::new(),
        builds: Vec::new(),
        times: BTreeMap::new(),
        rng: Rng::new(0xbe7c_de7e),
        report: DetectBenchReport {
            threads: rayon::current_num_threads(),
            ..Default::default()
        },
    };

    // The real frame.
    b.real_frame()?;

    // Generated scenes.
    for name in OBJECTS {
        b.get(name)?;
    }
    let k = Intrinsics::d415_640x480();
    let cam = SceneCamera {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        depth_scale_mm: DEPTH_SCALE_MM,
    };
    let camera = crate::refine::bop_pinhole(&cam, k.width, k.height);
    let table = box_mesh(Vec3::new(1.2, 1.2, 0.02), 0.05);
    for mode in [ObjectsPose::Resting, ObjectsPose::Random] {
        for seed in 0..o.seeds {
            b.generated(mode, seed, &k, &cam, &camera, &table)?;
        }
    }
    let Bench {
        mut report,
        times,
        builds,
        ..
    } = b;
    for r in &report.objects {
        let g = r.scene.split('/').next().unwrap_or("").to_owned();
        let f = report.found.entry(g.clone()).or_insert([0, 0]);
        f[0] += usize::from(r.found);
        f[1] += 1;
        let t = report.refine_within_5mm.entry(g).or_insert([0, 0]);
        t[0] += r.refine_within_5mm;
        t[1] += r.refine_trials;
    }
    report.image_s = times
        .iter()
        .map(|(k, v)| (k.clone(), Quantiles::of(v)))
        .collect();
    report.model_build_s = Quantiles::of(&builds);
    Ok(report)
}

/// Prints the report as a table.
pub fn print(r: &DetectBenchReport) {
    println!(
        "{:<20} {:<22} {:>9} {:>6} {:>10} {:>12} {:>8}",
        "scene", "object", "detect mm", "found", "refined mm", "trials <5mm", "visible"
    );
    for o in &r.objects {
        let mm = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        println!(
            "{:<20} {:<22} {:>9} {:>6} {:>10} {:>8}/{:<3} {:>8}",
            o.scene,
            o.object,
            mm(o.detect_add_s_mm),
            o.found,
            mm(o.refined_add_s_mm),
            o.refine_within_5mm,
            o.refine_trials,
            o.visible_px.map_or("-".to_owned(), |v| v.to_string())
        );
    }
    for (g, f) in &r.found {
        let t = r.refine_within_5mm.get(g).copied().unwrap_or([0, 0]);
        let q = r.image_s.get(g).copied().unwrap_or_default();
        println!(
            "{g}: found {}/{}; refine trials within 5 mm {}/{}; detection per image p50 {:.2} s, max {:.2} s",
            f[0], f[1], t[0], t[1], q.p50, q.max
        );
    }
}

/// The arguments of `dexrig bench detect`.
#[derive(clap::Args, Debug)]
pub struct DetectBenchArgs {
    /// Generated scenes per placement mode (resting, random), 0–1000.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(0..=1000))]
    pub seeds: u64,
    /// Refinement trials per object and scene, 0–10000.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(0..=10000))]
    pub trials: u64,
    /// Rayon threads, 1–256 (results do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = crate::flag::threads)]
    pub threads: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig bench detect` ([`run`]) on `--threads` workers and prints its report.
///
/// # Errors
/// As [`run`].
pub fn command(a: DetectBenchArgs) -> anyhow::Result<std::process::ExitCode> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.max(1))
        .build()?;
    let r = pool.install(|| {
        run(&DetectBenchOptions {
            seeds: a.seeds,
            trials: a.trials as usize,
            params: Default::default(),
        })
    })?;
    crate::cmd::report(&r, a.json, print)?;
    Ok(std::process::ExitCode::SUCCESS)
}
