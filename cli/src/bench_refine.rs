//! `dexrig bench refine`: `dexrig refine`'s per-estimate refinement ([`refine_estimate`], the
//! same code) on generated single-camera scenes that reproduce the failure modes seen on real
//! YCB-Video and DexYCB frames: small and thin objects, missing depth on glossy surfaces (with
//! the rim at the background's depth), and a hand in front.
//!
//! Each trial stands one YCB scan (or a built-in stand-in without the data folder) on a table
//! 0.75 m in front of a D415-like camera (640×480, stereo noise with edge artefacts, 0.1 mm
//! PNG units), turned at random, and starts the refinement from the true pose moved by exactly
//! 2 cm in a random direction and turned by exactly 10° about a random axis. A trial succeeds
//! when the refined pose is within 5 mm ADD-S of the truth; one the refinement rejects as a
//! divergence is written unrefined by `dexrig refine`, and counted apart here.

use std::collections::BTreeMap;

use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::hand::{default_hand, HandPose, Side};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::{box_mesh, builtin};
use dexrig_fit::mesh::{load_mesh_repaired, Mesh, MeshUnits};
use dexrig_fit::render::{render_depth, DepthImage as Rendered, RenderItem};
use dexrig_sim::noise::{D415Noise, Rng};

use crate::bop_io::{DepthImage, SceneCamera};
use crate::refine::{refine_estimate, NotRefined, RefineModel, RefineOptions};

/// The YCB scans tried, small and thin ones (the real frames' worst) included.
pub const OBJECTS: [&str; 12] = [
    "002_master_chef_can",
    "003_cracker_box",
    "004_sugar_box",
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "007_tuna_fish_can",
    "009_gelatin_box",
    "010_potted_meat_can",
    "024_bowl",
    "025_mug",
    "035_power_drill",
    "040_large_marker",
];

/// The scene conditions.
pub const CONDITIONS: [&str; 3] = ["clean", "glossy", "hand"];

/// PNG depth units (mm per raw unit), as DexYCB and YCB-Video.
const DEPTH_SCALE_MM: f64 = 0.1;

/// What to run.
#[derive(Debug, Clone)]
pub struct RefineBenchOptions {
    /// Trials per object and condition.
    pub trials: usize,
    /// Start translation error (m).
    pub init_m: f64,
    /// Start rotation error (rad).
    pub init_rad: f64,
    /// Seed of the scenes and starts.
    pub seed: u64,
    /// Refinement settings.
    pub refine: RefineOptions,
}

impl Default for RefineBenchOptions {
    fn default() -> Self {
        Self {
            trials: 8,
            init_m: 0.02,
            init_rad: 10f64.to_radians(),
            seed: 1,
            refine: RefineOptions::default(),
        }
    }
}

/// Results of a group of trials.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Group {
    /// Trials.
    pub trials: usize,
    /// Share of trials ending within 5 mm ADD-S.
    pub within_5mm_share: f64,
    /// Trials the refinement rejected as diverged (written unrefined by `dexrig refine`).
    pub diverged: usize,
    /// Trials not refined for too few points or inliers.
    pub not_refined: usize,
    /// Median ADD-S at the end (mm; unrefined trials count at their start).
    pub add_s_mm_p50: f64,
    /// Median ADD-S at the start (mm).
    pub start_add_s_mm_p50: f64,
    /// Trials with at least half of the object's pixels visible (not hidden by the hand).
    pub visible_half_trials: usize,
    /// Of those, the share ending within 5 mm ADD-S.
    pub visible_half_within_5mm_share: f64,
    /// Median share of the object's pixels visible.
    pub visible_share_p50: f64,
}

/// The report (`--json` keys).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RefineBenchReport {
    /// All trials.
    pub all: Group,
    /// Per condition (`clean`, `glossy`, `hand`).
    pub by_condition: BTreeMap<String, Group>,
    /// Per object name.
    pub by_object: BTreeMap<String, Group>,
    /// Start error: translation (mm) and rotation (deg).
    pub init_mm: f64,
    /// See `init_mm`.
    pub init_deg: f64,
    /// Where each object's mesh came from.
    pub source: Vec<String>,
}

#[derive(Debug, Clone, Copy)]
struct Trial {
    visible: f64,
    start_mm: f64,
    end_mm: f64,
    outcome: Result<(), NotRefined>,
}

fn group(ts: &[Trial]) -> Group {
    let med = |mut v: Vec<f64>| {
        if v.is_empty() {
            return f64::NAN;
        }
        v.sort_by(f64::total_cmp);
        v[(v.len() - 1) / 2]
    };
    Group {
        trials: ts.len(),
        within_5mm_share: ts.iter().filter(|t| t.end_mm < 5.0).count() as f64
            / ts.len().max(1) as f64,
        diverged: ts
            .iter()
            .filter(|t| t.outcome == Err(NotRefined::Diverged))
            .count(),
        not_refined: ts
            .iter()
            .filter(|t| {
                matches!(
                    t.outcome,
                    Err(NotRefined::FewPoints(_) | NotRefined::FewInliers(_))
                )
            })
            .count(),
        add_s_mm_p50: med(ts.iter().map(|t| t.end_mm).collect()),
        start_add_s_mm_p50: med(ts.iter().map(|t| t.start_mm).collect()),
        visible_half_trials: ts.iter().filter(|t| t.visible >= 0.5).count(),
        visible_half_within_5mm_share: ts
            .iter()
            .filter(|t| t.visible >= 0.5 && t.end_mm < 5.0)
            .count() as f64
            / ts.iter().filter(|t| t.visible >= 0.5).count().max(1) as f64,
        visible_share_p50: med(ts.iter().map(|t| t.visible).collect()),
    }
}

/// The objects: YCB scans from the data folder, or built-in stand-ins (names say which).
fn objects() -> anyhow::Result<Vec<(String, String, Mesh)>> {
    let dir = dexrig_capture::sim::data_dir().map(|d| d.join("ycb"));
    let mut out = Vec::new();
    match dir.filter(|d| d.is_dir()) {
        Some(d) => {
            for name in OBJECTS {
                let path = d.join(format!("{name}.obj"));
                let (mesh, _) = load_mesh_repaired(&path, MeshUnits::Metres)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                out.push((name.to_owned(), path.display().to_string(), mesh));
            }
        }
        None => {
            if std::env::var("CI").as_deref() == Ok("true") {
                anyhow::bail!(
                    "CI=true but no YCB meshes in $DEXRIG_DATA/ycb or ../shared/data/ycb"
                );
            }
            for name in ["box", "cylinder", "sphere"] {
                let mesh = builtin(name).ok_or_else(|| anyhow::anyhow!("no builtin {name}"))?;
                out.push((name.to_owned(), format!("builtin:{name}"), mesh));
            }
        }
    }
    Ok(out)
}

/// `T_camera_table`: the table 0.75 m along the optical axis, seen from 50° above it.
fn table_pose() -> Pose {
    Pose::new(
        Vec3::new(0.0, 0.0, 0.75),
        Vec3::new((180f64 - 50.0).to_radians(), 0.0, 0.0),
    )
}

/// One scene's depth (m), the object's true pose (`T_camera_object`) and the share of its
/// pixels not hidden by the hand.
fn scene(
    mesh: &Mesh,
    condition: &str,
    rng: &mut Rng,
    camera: &Camera,
    table: &Mesh,
    hand: &(Vec<Vec3>, Vec<[u32; 3]>),
) -> (Rendered, Pose, f64) {
    let k = camera.intrinsics;
    let (lo, hi) = mesh.bounds();
    let yaw = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
    let on_table = Pose::translation(rng.range(-0.04, 0.04), rng.range(-0.04, 0.04), -lo.z)
        * Pose::rotation(Vec3::z() * yaw);
    let truth = table_pose() * on_table;
    let table_item = RenderItem {
        vertices: table.vertices(),
        faces: table.faces(),
        pose: table_pose() * Pose::translation(0.0, 0.0, -0.01),
    };
    let object_item = RenderItem {
        vertices: mesh.vertices(),
        faces: mesh.faces(),
        pose: truth,
    };
    let mut items = vec![object_item, table_item];
    if condition == "hand" {
        // A hand between the camera and the object, 6–10 cm in front of its centre and
        // beside it by 1–4 cm, turned at random: it hides part of the object.
        let centre = truth.transform_point(&((lo + hi) / 2.0).into()).coords;
        let toward = -centre.normalize();
        let side = toward.cross(&Vec3::y()).normalize();
        let target = centre + toward * rng.range(0.06, 0.10) + side * rng.range(0.01, 0.04);
        let c: Vec3 = hand.0.iter().sum::<Vec3>() / hand.0.len().max(1) as f64;
        let r = Pose::rotation(rng.unit_vector() * rng.range(0.0, std::f64::consts::PI));
        let place = Pose::translation(target.x, target.y, target.z)
            * r
            * Pose::translation(-c.x, -c.y, -c.z);
        items.push(RenderItem {
            vertices: &hand.0,
            faces: &hand.1,
            pose: place,
        });
    }
    let mut img = Rendered::empty(k.width, k.height);
    render_depth(camera, &items, &mut img);
    let mut alone = Rendered::empty(k.width, k.height);
    render_depth(camera, &items[..1], &mut alone);
    let object_px = alone.data.iter().filter(|z| **z > 0.0).count();
    let visible_px = img
        .data
        .iter()
        .zip(&alone.data)
        .filter(|(s, o)| **o > 0.0 && (**s - **o).abs() < 1e-4)
        .count();
    let visible_share = visible_px as f64 / object_px.max(1) as f64;
    if condition == "glossy" {
        // The object's visible pixels: 40 % removed in 6×6 blocks, and its rim at the table's
        // depth behind it (what stereo does on glossy, dark and thin surfaces).
        let mut back = Rendered::empty(k.width, k.height);
        render_depth(camera, &items[1..2], &mut back);
        let w = k.width as usize;
        let visible: Vec<bool> = img
            .data
            .iter()
            .zip(&alone.data)
            .map(|(s, o)| *o > 0.0 && (s - o).abs() < 1e-4)
            .collect();
        let n_vis = visible.iter().filter(|v| **v).count();
        let idx: Vec<usize> = (0..visible.len()).filter(|i| visible[*i]).collect();
        let mut removed = 0;
        let mut guard = 0;
        while removed * 10 < n_vis * 4 && !idx.is_empty() && guard < 100_000 {
            guard += 1;
            let i = idx[(rng.next_u64() % idx.len() as u64) as usize];
            let (u, v) = (i % w, i / w);
            for dv in 0..6 {
                for du in 0..6 {
                    let j = (v + dv) * w + u + du;
                    if u + du < w && j < img.data.len() && visible[j] && img.data[j] > 0.0 {
                        img.data[j] = 0.0;
                        removed += 1;
                    }
                }
            }
        }
        let h = k.height as usize;
        for v in 1..h.saturating_sub(1) {
            for u in 1..w - 1 {
                let i = v * w + u;
                let rim = visible[i] && [i - 1, i + 1, i - w, i + w].iter().any(|&j| !visible[j]);
                if rim && img.data[i] > 0.0 {
                    img.data[i] = back.data[i];
                }
            }
        }
    }
    D415Noise {
        edges: D415Noise::with_edge_artifacts().edges,
        ..D415Noise::default()
    }
    .apply(&mut img, k.fx, rng);
    (img, truth, visible_share)
}

/// A rendered depth image (m) in 16-bit PNG units of `scale_mm` mm each (0: no depth).
pub fn to_png_units(img: &Rendered, scale_mm: f64) -> DepthImage {
    DepthImage {
        width: img.width,
        height: img.height,
        data: img
            .data
            .iter()
            .map(|z| {
                (f64::from(*z) * 1000.0 / scale_mm)
                    .round()
                    .clamp(0.0, 65535.0) as u16
            })
            .collect(),
    }
}

/// Runs the benchmark.
///
/// # Errors
/// A YCB mesh that cannot be loaded, or a degenerate mesh.
pub fn run(o: &RefineBenchOptions) -> anyhow::Result<RefineBenchReport> {
    let k = Intrinsics::d415_640x480();
    let camera = Camera {
        serial: "bench".into(),
        intrinsics: k,
        pose: Pose::identity(),
    };
    let cam = SceneCamera {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        depth_scale_mm: DEPTH_SCALE_MM,
    };
    let table = box_mesh(Vec3::new(1.2, 1.2, 0.02), 0.05);
    let hm = default_hand(Side::Right);
    let hs = hm.shaped(&[0.0; 10]);
    let posed = hm.pose(&hs, &HandPose::default());
    let hand = (posed.vertices, hm.faces.clone());
    let objs = objects()?;
    let mut all = Vec::new();
    let mut by_condition: BTreeMap<String, Vec<Trial>> = BTreeMap::new();
    let mut by_object: BTreeMap<String, Vec<Trial>> = BTreeMap::new();
    for (oi, (name, _, mesh)) in objs.iter().enumerate() {
        let model = RefineModel::new(mesh.clone(), name)?;
        for (ci, condition) in CONDITIONS.iter().enumerate() {
            for t in 0..o.trials {
                let mut rng = Rng::new(
                    o.seed
                        .wrapping_mul(1_000_003)
                        .wrapping_add((oi * 1000 + ci * 100 + t) as u64),
                );
                let (img, truth, visible) =
                    scene(mesh, condition, &mut rng, &camera, &table, &hand);
                let depth = to_png_units(&img, DEPTH_SCALE_MM);
                let dir = rng.unit_vector();
                let axis = rng.unit_vector();
                let init = Pose::from_parts(
                    nalgebra::Translation3::from(truth.translation.vector + dir * o.init_m),
                    nalgebra::UnitQuaternion::from_scaled_axis(axis * o.init_rad) * truth.rotation,
                );
                let start_mm = dexrig_fit::metrics::add_s(&model.sdf, &init, &truth) * 1e3;
                let outcome = refine_estimate(&model, &init, &cam, &depth, &o.refine);
                let end = match outcome {
                    Ok(p) => p,
                    Err(_) => init,
                };
                let end_mm = dexrig_fit::metrics::add_s(&model.sdf, &end, &truth) * 1e3;
                let tr = Trial {
                    visible,
                    start_mm,
                    end_mm,
                    outcome: outcome.map(|_| ()),
                };
                all.push(tr);
                by_condition
                    .entry((*condition).to_owned())
                    .or_default()
                    .push(tr);
                by_object.entry(name.clone()).or_default().push(tr);
            }
        }
    }
    Ok(RefineBenchReport {
        all: group(&all),
        by_condition: by_condition
            .iter()
            .map(|(k, v)| (k.clone(), group(v)))
            .collect(),
        by_object: by_object
            .iter()
            .map(|(k, v)| (k.clone(), group(v)))
            .collect(),
        init_mm: o.init_m * 1e3,
        init_deg: o.init_rad.to_degrees(),
        source: objs.iter().map(|(_, s, _)| s.clone()).collect(),
    })
}

/// Prints the report as a table.
pub fn print(r: &RefineBenchReport) {
    let row = |name: &str, g: &Group| {
        println!(
            "{name:<22} {:>4} trials  {:>5.1} % within 5 mm ({:>5.1} % of {:>3} at least half visible)  diverged {:>2}  unrefined {:>2}  ADD-S p50 {:>5.2} mm (start {:>5.1})",
            g.trials,
            g.within_5mm_share * 100.0,
            g.visible_half_within_5mm_share * 100.0,
            g.visible_half_trials,
            g.diverged,
            g.not_refined,
            g.add_s_mm_p50,
            g.start_add_s_mm_p50
        );
    };
    println!(
        "dexrig bench refine: starts {:.0} mm / {:.0}° off the truth",
        r.init_mm, r.init_deg
    );
    row("all", &r.all);
    for (k, g) in &r.by_condition {
        row(k, g);
    }
    for (k, g) in &r.by_object {
        row(k, g);
    }
}

/// The arguments of `dexrig bench refine`.
#[derive(clap::Args, Debug)]
pub struct RefineBenchArgs {
    /// Trials per object and condition, 1–10000.
    #[arg(long, default_value_t = 8, value_parser = crate::flag::trials)]
    pub trials: usize,
    /// Seed of the scenes and starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The refinement without its multi-start and supporting-plane removal (one start, every
    /// point), for comparison.
    #[arg(long)]
    pub plain: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig bench refine` ([`run`]) and prints its report.
///
/// # Errors
/// `--trials 0`, or as [`run`].
pub fn command(a: RefineBenchArgs) -> anyhow::Result<std::process::ExitCode> {
    if a.trials == 0 {
        anyhow::bail!("--trials 0: use at least 1");
    }
    let mut refine = RefineOptions::default();
    if a.plain {
        refine.start_offset_m = 0.0;
        refine.plane_m = 0.0;
    }
    let r = run(&RefineBenchOptions {
        trials: a.trials,
        seed: a.seed,
        refine,
        ..Default::default()
    })?;
    crate::cmd::report(&r, a.json, print)?;
    Ok(std::process::ExitCode::SUCCESS)
}
