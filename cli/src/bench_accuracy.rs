//! `dexrig bench accuracy`: the tracker against a scene it was not built from.
//!
//! It runs the rig as real processes ([`crate::launch`]): 8 pre-rendering `dexrig-capture --source
//! sim` cameras rendering the chosen hand (`--hand-model`, `--hand-scale`, `--side`) and the
//! YCB scans, and `dexrig-fitd` fitting the built-in default hand and the scans. It watches the
//! pose service as a downstream consumer would and scores every set against the sim scene,
//! computed here from the set's frame slot: truth never enters the daemon unless `--init
//! truth`. Truth keypoints are the *rendered* hand's own joints, so MPJPE includes the model
//! mismatch. The scene loops every 11 s: the 10 s grasp, then 1 s in which the hand is away
//! from every view (`--hand-leaves`), so the hand must be found again.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use dexrig_capture::sim::{ObjectsPose, Placement, SceneSpec, SimHand, SimObjects, SimScene};
use dexrig_fit::hand::Side;
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::sdf::MeshSdf;
use dexrig_ipc_schema::{HAND_LOST, HAND_TRACKING};

use crate::launch::{RigRun, RigSpec};

/// What to run.
#[derive(Debug, Clone)]
pub struct AccuracyOptions {
    /// The rendered hand.
    pub hand: SimHand,
    /// Its size (0.8–1.2).
    pub hand_scale: f64,
    /// Its side.
    pub side: Side,
    /// Start from truth (`true`) or from nothing.
    pub init_truth: bool,
    /// Seconds of pose sets to score (after the rig is ready).
    pub seconds: f64,
    /// Busy threads beside the rig for its whole length (a slower machine).
    pub load: usize,
    /// The daemon estimates the subject's hand shape (`[hand] estimate_shape`).
    pub estimate_shape: bool,
    /// How the sim places the table objects (`--objects-pose`).
    pub objects_pose: ObjectsPose,
    /// The placement seed (`--seed`; unused when upright).
    pub seed: u64,
}

/// Mean, 90th percentile, max.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Spread {
    /// Mean.
    pub mean: f64,
    /// 90th percentile (nearest rank).
    pub p90: f64,
    /// Maximum.
    pub max: f64,
    /// Samples.
    pub n: usize,
}

fn spread(xs: &[f64]) -> Spread {
    if xs.is_empty() {
        return Spread::default();
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((0.9 * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Spread {
        mean: v.iter().sum::<f64>() / v.len() as f64,
        p90: v[rank - 1],
        max: v[v.len() - 1],
        n: v.len(),
    }
}

/// Per-set figures of an [`AccuracyReport`].
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct AccuracySeries {
    /// (frame slot, MPJPE mm) of each set with the hand tracked.
    pub hand: Vec<(u64, f64)>,
}

/// The result (`--json` keys).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct AccuracyReport {
    /// MPJPE (mm) over the sets where the hand is tracked.
    pub hand_mpjpe_mm: Spread,
    /// Procrustes-aligned MPJPE (scale, rotation, translation), mm.
    pub hand_pa_mpjpe_mm: Spread,
    /// Area under the PCK curve, 0–50 mm in 100 steps (dex-ycb-toolkit / FreiHAND `EvalUtil`).
    pub hand_auc_50mm: f64,
    /// Sets from the first scored set to the first with the hand `tracking`.
    pub hand_acquire_sets: Option<u64>,
    /// After the hand left every view for 1 s and came back: sets from its return to
    /// `tracking` (the worst return seen; `None`: no return seen, or never tracked again).
    pub hand_reacquire_sets: Option<u64>,
    /// Returns of the hand seen.
    pub hand_returns: u64,
    /// Share of the sets with the hand in view in which it is `tracking`.
    pub hand_tracked_share: f64,
    /// Per object name: ADD-S (mm) over the sets where it has a pose.
    pub object_add_s_mm: BTreeMap<String, Spread>,
    /// Sets in which some object was declared lost, other than right after it jumped (see
    /// `object_jumps`).
    pub object_losses: u64,
    /// The sim's loop jumps back to its start: the lifted can is back on the table at once.
    /// Declaring it lost there is right; from the jump until the daemon reports it tracked again
    /// (at least 5 sets, at most 90), its sets count in `object_relocate_sets`, not in its ADD-S
    /// or in `object_losses`.
    pub object_jumps: u64,
    /// The longest wait, in sets, from an object's jump to its being reported tracked again.
    pub object_relocate_sets: Option<u64>,
    /// Sets, with the hand in view, in which it was declared lost.
    pub hand_losses: u64,
    /// `truth` or `none`.
    pub init: String,
    /// `default` or `webxr`.
    pub hand_model: String,
    /// The rendered hand's size.
    pub hand_scale: f64,
    /// `right` or `left`.
    pub side: String,
    /// Where each object's mesh came from (scan path or built-in stand-in).
    pub source: Vec<String>,
    /// How the sim placed the table objects: `upright`, `resting` or `random`.
    pub objects_pose: String,
    /// The placement seed (unused when upright).
    pub seed: u64,
    /// Pose sets scored.
    pub sets: u64,
    /// Pose sets the daemon published, between the first and the last scored, that the
    /// scorer did not see (gaps in their `sequence`: its subscriber's buffer overran while it
    /// was starved of CPU). Their figures are in the recording (`dexrig eval`), not here.
    pub sets_unseen: u64,
    /// Per-set figures, in the order scored (`dexrig eval --json`'s `series` has the same
    /// shape, so the two can be matched by frame slot).
    pub series: AccuracySeries,
    /// Processes: real (`dexrig-capture` × 8 and `dexrig-fitd`).
    pub mode: String,
    /// Busy threads beside the rig.
    pub load: usize,
    /// The daemon's fused points per set, median.
    pub points_p50: f64,
    /// The tracker's estimate of the subject's hand shape (its model's scale, palm, girth and
    /// finger scales) and its state (`estimating`, `estimated`, `kept`), from the daemon's
    /// summary.
    pub hand_shape: Option<dexrig_track::stats::HandShapeReport>,
    /// Tracks the daemon replaced because a fresh search explained the points better (its
    /// checks of each new track), from its summary.
    pub hand_switches: u64,
    /// Per object name: sets from the first scored set to the first in which its pose is
    /// right (ADD-S below 10 % of its diameter, BOP's threshold); `None`: never right.
    pub object_found_sets: BTreeMap<String, Option<u64>>,
    /// Per object name: the longest run of sets in which it had a pose that was wrong (ADD-S
    /// at or above 10 % of its diameter).
    pub object_wrong_sets_max: BTreeMap<String, u64>,
    /// Object detections the daemon ran (its summary's `object_detections`).
    pub object_detections: u64,
    /// Their time (ms, the summary's `object_detect_ms`).
    pub object_detect_ms: dexrig_track::stats::P50Max,
    /// Tracked poses the detector replaced (the summary's `object_redetections`).
    pub object_redetections: u64,
    /// Whole hand searches the daemon ran (its summary's `hand_searches`).
    pub hand_searches: u64,
    /// Their times (ms, the summary's `hand_search_ms`: p50, p90, max among others).
    pub hand_search_ms: dexrig_track::stats::Quantiles,
    /// Candidate hand poses its worker fitted (the summary's `hand_search_candidates`).
    pub hand_search_candidates: u64,
    /// Time its hand worker waited for the tracker to finish a set (ms, the summary's
    /// `hand_search_paused_ms`).
    pub hand_search_paused_ms: f64,
    /// Frame sets the daemon dropped because its tracker was busy (its summary's
    /// `framesets_dropped`).
    pub framesets_dropped: u64,
}

/// Procrustes-aligned MPJPE (m): `b` aligned to `a` with scale, rotation and translation.
pub fn pa_mpjpe(est: &[Vec3; 21], truth: &[Vec3; 21]) -> f64 {
    let mu_e: Vec3 = est.iter().sum::<Vec3>() / 21.0;
    let mu_t: Vec3 = truth.iter().sum::<Vec3>() / 21.0;
    let mut cov = nalgebra::Matrix3::zeros();
    let mut var_e = 0.0;
    for (e, t) in est.iter().zip(truth) {
        let (de, dt) = (e - mu_e, t - mu_t);
        cov += dt * de.transpose();
        var_e += de.norm_squared();
    }
    let svd = cov.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return f64::NAN;
    };
    let mut d = nalgebra::Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let s = (svd.singular_values.component_mul(&d.diagonal())).sum() / var_e.max(1e-18);
    est.iter()
        .zip(truth)
        .map(|(e, t)| ((r * (e - mu_e)) * s + mu_t - t).norm())
        .sum::<f64>()
        / 21.0
}

/// AUC of PCK over 0–50 mm (100 thresholds), from per-keypoint errors (mm).
pub fn auc_50mm(errors_mm: &[f64]) -> f64 {
    if errors_mm.is_empty() {
        return 0.0;
    }
    let n = 100;
    let th: Vec<f64> = (0..n).map(|i| 50.0 * i as f64 / (n - 1) as f64).collect();
    let pck: Vec<f64> = th
        .iter()
        .map(|t| errors_mm.iter().filter(|e| **e <= *t).count() as f64 / errors_mm.len() as f64)
        .collect();
    let mut area = 0.0;
    for i in 1..n {
        area += (th[i] - th[i - 1]) * (pck[i] + pck[i - 1]) / 2.0;
    }
    area / 50.0
}

fn pose_of(a: &[f64; 7]) -> Pose {
    Pose::from_parts(
        nalgebra::Translation3::new(a[4], a[5], a[6]),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            a[3], a[0], a[1], a[2],
        )),
    )
}

/// Runs the benchmark.
///
/// # Errors
/// The scene cannot be built, or the rig fails (its logs are quoted).
pub fn run(o: &AccuracyOptions) -> anyhow::Result<AccuracyReport> {
    let scene_spec = SceneSpec {
        hand: o.hand,
        hand_scale: o.hand_scale,
        side: o.side,
        objects: SimObjects::Ycb,
        hand_leaves: true,
    };
    let scene = SimScene::with_placement(
        &scene_spec,
        Placement {
            mode: o.objects_pose,
            seed: o.seed,
        },
    )?;
    let work = std::env::temp_dir().join(format!("dexrig-accuracy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let side = if o.side == Side::Left {
        "left"
    } else {
        "right"
    };
    let spec = RigSpec {
        init_from_truth: o.init_truth,
        scene: scene_spec.clone(),
        objects_pose: o.objects_pose,
        seed: o.seed,
        tracker_hand: format!(
            "side = {side:?}\nmodel = \"builtin\"\nestimate_shape = {}\n",
            o.estimate_shape
        ),
        ..RigSpec::sim("acc", work.clone(), None)?
    };
    let _load = crate::bench_latency::BusyLoad::start(o.load)?;
    let mut run = RigRun::start(spec, Duration::from_millis(500))?;
    let mut watch = run.watch_poses()?;
    let mut scorer = Scorer::new(&scene)?;
    let t0 = Instant::now();
    let seconds = o.seconds.max(1.0);
    run.wait_for_poses(
        &mut watch,
        "the benchmark's seconds of pose sets",
        Duration::from_secs_f64(seconds + 240.0),
        |p| {
            scorer.observe(p);
            t0.elapsed().as_secs_f64() >= seconds
        },
    )?;
    let summary = run.stop();
    // DEXRIG_TRACE keeps the daemon's config and log for a look.
    if std::env::var_os("DEXRIG_TRACE").is_none() {
        let _ = std::fs::remove_dir_all(&work);
    } else {
        eprintln!("kept {}", work.display());
    }
    let mut r = scorer.report(o.init_truth);
    r.load = o.load;
    r.points_p50 = summary.as_ref().map_or(f64::NAN, |s| s.points_p50);
    r.hand_switches = summary.as_ref().map_or(0, |s| s.hand_switches);
    if let Ok(s) = &summary {
        r.object_detections = s.object_detections;
        r.object_detect_ms = s.object_detect_ms;
        r.object_redetections = s.object_redetections;
        r.hand_searches = s.hand_searches;
        r.hand_search_ms = s.hand_search_ms;
        r.hand_search_candidates = s.hand_search_candidates;
        r.hand_search_paused_ms = s.hand_search_paused_ms;
        r.framesets_dropped = s.framesets_dropped;
    }
    r.hand_shape = summary.ok().map(|s| s.hand_shape);
    Ok(r)
}

/// Scores pose messages against the sim scene they came from, by frame slot, outside the
/// daemon (as a downstream consumer would).
pub struct Scorer<'a> {
    scene: &'a SimScene,
    sdfs: Vec<MeshSdf>,
    mpjpe: Vec<f64>,
    pa: Vec<f64>,
    kp_err: Vec<f64>,
    adds: Vec<Vec<f64>>,
    /// Per object: 10 % of its diameter (m), BOP's ADD-S threshold.
    right_m: Vec<f64>,
    /// Per object: the set (1-based) in which its pose was first right.
    found_at: Vec<Option<u64>>,
    /// Per object: the run of sets with a wrong pose now, and the longest.
    wrong_run: Vec<(u64, u64)>,
    sets: u64,
    tracked: u64,
    hand_losses: u64,
    object_losses: u64,
    object_jumps: u64,
    /// Per object: sets since it jumped, while it is not re-tracked.
    jump_wait: Vec<Option<u64>>,
    relocate: Option<u64>,
    last_truth: Option<Vec<Pose>>,
    acquire: Option<u64>,
    returned_at: Option<u64>,
    reacquire: Option<u64>,
    returns: u64,
    was_present: bool,
    present_sets: u64,
    /// `DEXRIG_TRACE` is set: one line per set on stderr.
    trace: bool,
    /// The last pose message's sequence, and the sets the daemon published that were not
    /// seen between the first and the last (gaps in `sequence`).
    last_sequence: Option<u64>,
    unseen: u64,
    /// (frame slot, MPJPE mm) of each set with the hand tracked, in order.
    hand_series: Vec<(u64, f64)>,
}

impl<'a> Scorer<'a> {
    /// A scorer for `scene` (builds its objects' BVHs).
    ///
    /// # Errors
    /// An object mesh the BVH refuses.
    pub fn new(scene: &'a SimScene) -> anyhow::Result<Self> {
        let sdfs: Vec<MeshSdf> = scene
            .objects()
            .iter()
            .map(|ob| MeshSdf::new(&ob.mesh, &ob.name))
            .collect::<Result<_, _>>()?;
        let n = sdfs.len();
        Ok(Self {
            scene,
            sdfs,
            mpjpe: Vec::new(),
            pa: Vec::new(),
            kp_err: Vec::new(),
            adds: vec![Vec::new(); n],
            right_m: scene
                .objects()
                .iter()
                .map(|ob| 0.1 * ob.mesh.diameter())
                .collect(),
            found_at: vec![None; n],
            wrong_run: vec![(0, 0); n],
            sets: 0,
            tracked: 0,
            hand_losses: 0,
            object_losses: 0,
            object_jumps: 0,
            jump_wait: vec![None; n],
            relocate: None,
            last_truth: None,
            acquire: None,
            returned_at: None,
            reacquire: None,
            returns: 0,
            was_present: true,
            present_sets: 0,
            last_sequence: None,
            unseen: 0,
            hand_series: Vec::new(),
            trace: std::env::var_os("DEXRIG_TRACE").is_some(),
        })
    }

    /// Scores one pose message.
    pub fn observe(&mut self, p: &dexrig_ipc_schema::PoseMessage) {
        let scene = self.scene;
        self.sets += 1;
        if let Some(last) = self.last_sequence {
            self.unseen += p.sequence.saturating_sub(last).saturating_sub(1);
        }
        self.last_sequence = Some(p.sequence);
        let sets = self.sets;
        let slot = p.frame_slot;
        let present = scene.hand_present(slot);
        if present && !self.was_present {
            self.returns += 1;
            self.returned_at = Some(sets);
        }
        self.was_present = present;
        self.present_sets += u64::from(present);
        if p.hand_state == HAND_TRACKING && present {
            if let Some(r) = self.returned_at.take() {
                let wait = sets - r;
                self.reacquire = Some(self.reacquire.map_or(wait, |w| w.max(wait)));
            }
            self.tracked += 1;
            self.acquire.get_or_insert(sets - 1);
            let truth = scene.keypoints(slot);
            let est: [Vec3; 21] = p.keypoints.map(Vec3::from);
            let errs: Vec<f64> = est
                .iter()
                .zip(&truth)
                .map(|(a, b)| (a - b).norm() * 1e3)
                .collect();
            let mpjpe = errs.iter().sum::<f64>() / 21.0;
            self.mpjpe.push(mpjpe);
            self.hand_series.push((slot, mpjpe));
            self.kp_err.extend(errs);
            self.pa.push(pa_mpjpe(&est, &truth) * 1e3);
        }
        if p.hand_state == HAND_LOST && present {
            self.hand_losses += 1;
        }
        let truth_objects = scene.object_poses(slot);
        let mut any_lost = false;
        let n = usize::from(p.object_count);
        for (k, ((sdf, adds), truth)) in self
            .sdfs
            .iter()
            .zip(self.adds.iter_mut())
            .zip(&truth_objects)
            .enumerate()
            .take(n)
        {
            let q = p.object_quality[k];
            // A jump of the truth (the loop's restart): wait for the daemon to find it again.
            let jumped = self
                .last_truth
                .as_ref()
                .and_then(|l| l.get(k))
                .is_some_and(|l| (l.translation.vector - truth.translation.vector).norm() > 0.05);
            if jumped {
                self.object_jumps += 1;
                self.jump_wait[k] = Some(0);
            }
            if let Some(w) = self.jump_wait[k] {
                let tracked = q.lost == 0 && q.inliers > 0;
                if (w >= 5 && tracked) || w >= 90 {
                    self.relocate = Some(self.relocate.map_or(w, |r| r.max(w)));
                    self.jump_wait[k] = None;
                } else {
                    self.jump_wait[k] = Some(w + 1);
                    continue;
                }
            }
            any_lost |= q.lost != 0 && q.inliers > 0;
            if q.inliers > 0 {
                let est = pose_of(&p.object_poses[k]);
                let e = dexrig_fit::metrics::add_s(sdf, &est, truth);
                adds.push(e * 1e3);
                let run = &mut self.wrong_run[k];
                if e < self.right_m[k] {
                    self.found_at[k].get_or_insert(sets);
                    run.0 = 0;
                } else {
                    run.0 += 1;
                    run.1 = run.1.max(run.0);
                }
            }
        }
        self.object_losses += u64::from(any_lost);
        self.last_truth = Some(truth_objects);
        if self.trace {
            let last = |v: &Vec<f64>| v.last().copied().unwrap_or(f64::NAN);
            // Per keypoint group (DexYCB order): wrist, MCPs, PIP/DIP, tips (mm).
            let n = self.kp_err.len();
            let group = |ks: &[usize]| {
                if p.hand_state == HAND_TRACKING && n >= 21 {
                    ks.iter().map(|k| self.kp_err[n - 21 + k]).sum::<f64>() / ks.len() as f64
                } else {
                    f64::NAN
                }
            };
            eprintln!(
                "set {sets} slot {slot}: hand {} rms {:.1} mm conf {:.2} MPJPE {:.1} mm (wrist {:.0}, mcp {:.0}, pip/dip {:.0}, tip {:.0}) wrist at {:?} (truth {:?}); ADD-S {:?} mm",
                dexrig_ipc_schema::hand_state_name(p.hand_state),
                p.hand_quality.rms_m * 1e3,
                p.hand_quality.confidence,
                if p.hand_state == HAND_TRACKING {
                    last(&self.mpjpe)
                } else {
                    f64::NAN
                },
                group(&[0]),
                group(&[1, 5, 9, 13, 17]),
                group(&[2, 3, 6, 7, 10, 11, 14, 15, 18, 19]),
                group(&[4, 8, 12, 16, 20]),
                p.keypoints[0].map(|x| (x * 1e3).round()),
                {
                    let t = scene.keypoints(slot)[0];
                    [t.x, t.y, t.z].map(|x| (x * 1e3).round())
                },
                self.adds
                    .iter()
                    .map(|a| (last(a) * 10.0).round() / 10.0)
                    .collect::<Vec<_>>()
            );
        }
    }

    /// The figures so far.
    pub fn report(&self, init_truth: bool) -> AccuracyReport {
        let spec = self.scene.spec();
        AccuracyReport {
            hand_mpjpe_mm: spread(&self.mpjpe),
            hand_pa_mpjpe_mm: spread(&self.pa),
            hand_auc_50mm: auc_50mm(&self.kp_err),
            hand_acquire_sets: self.acquire,
            hand_reacquire_sets: if self.returned_at.is_some() {
                None
            } else {
                self.reacquire
            },
            hand_returns: self.returns,
            hand_tracked_share: self.tracked as f64 / self.present_sets.max(1) as f64,
            object_add_s_mm: self
                .scene
                .objects()
                .iter()
                .map(|o| o.name.clone())
                .zip(self.adds.iter().map(|a| spread(a)))
                .collect(),
            object_losses: self.object_losses,
            object_jumps: self.object_jumps,
            object_relocate_sets: self.relocate,
            hand_losses: self.hand_losses,
            init: if init_truth { "truth" } else { "none" }.into(),
            hand_model: spec.hand.name().into(),
            hand_scale: spec.hand_scale,
            side: if spec.side == Side::Left {
                "left"
            } else {
                "right"
            }
            .into(),
            source: self.scene.object_sources(),
            objects_pose: self.scene.placement().mode.name().into(),
            seed: self.scene.placement().seed,
            sets: self.sets,
            sets_unseen: self.unseen,
            series: AccuracySeries {
                hand: self.hand_series.clone(),
            },
            mode: "processes: 8 dexrig-capture --source sim --prerender, dexrig-fitd".into(),
            load: 0,
            points_p50: f64::NAN,
            hand_shape: None,
            hand_switches: 0,
            object_found_sets: self
                .scene
                .objects()
                .iter()
                .map(|o| o.name.clone())
                .zip(self.found_at.iter().map(|f| f.map(|s| s - 1)))
                .collect(),
            object_wrong_sets_max: self
                .scene
                .objects()
                .iter()
                .map(|o| o.name.clone())
                .zip(self.wrong_run.iter().map(|r| r.1))
                .collect(),
            object_detections: 0,
            object_detect_ms: dexrig_track::stats::P50Max::default(),
            object_redetections: 0,
            hand_searches: 0,
            hand_search_ms: dexrig_track::stats::Quantiles::default(),
            hand_search_candidates: 0,
            hand_search_paused_ms: 0.0,
            framesets_dropped: 0,
        }
    }
}

/// The arguments of `dexrig bench accuracy`.
#[derive(clap::Args, Debug)]
pub struct AccuracyArgs {
    /// The sim scene and start.
    #[command(flatten)]
    pub scene: crate::cmd::SceneArgs,
    /// Seconds of pose sets scored, above 0, at most 86400.
    #[arg(long, default_value_t = 20.0, value_parser = crate::flag::seconds)]
    pub seconds: f64,
    /// Busy threads beside the rig for its whole length (a slower machine), 0–64.
    #[arg(long, default_value_t = 0, value_parser = crate::flag::load)]
    pub load: usize,
    /// `estimate`: the daemon estimates the subject's hand shape from its first tracked
    /// sets, then freezes it; `fixed`: it keeps its model's own shape.
    #[arg(long, default_value = "estimate", value_parser = ["estimate", "fixed"])]
    pub shape: String,
    /// Seed of the placement with --objects-pose resting or random (which then seeds the
    /// sim cameras' noise too).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig bench accuracy` ([`run`]): its report as one line of JSON with `--json`,
/// else pretty-printed JSON.
///
/// # Errors
/// As [`run`].
pub fn command(a: AccuracyArgs) -> anyhow::Result<std::process::ExitCode> {
    let scene = &a.scene;
    let r = run(&AccuracyOptions {
        hand: scene.hand()?,
        hand_scale: scene.hand_scale,
        side: scene.side(),
        init_truth: scene.init == "truth",
        seconds: a.seconds,
        load: a.load,
        estimate_shape: a.shape == "estimate",
        objects_pose: scene.objects_pose(),
        seed: a.seed,
    })?;
    if a.json {
        crate::cmd::print_json(&r)?;
    } else {
        println!("{}", serde_json::to_string_pretty(&r)?);
    }
    Ok(std::process::ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pa_mpjpe_removes_scale_rotation_and_translation_and_auc_is_a_share() {
        let truth: [Vec3; 21] = std::array::from_fn(|i| {
            Vec3::new(
                i as f64 * 0.01,
                (i * i) as f64 * 1e-3,
                (i % 3) as f64 * 0.02,
            )
        });
        let r = nalgebra::UnitQuaternion::from_scaled_axis(Vec3::new(0.3, -0.2, 0.5));
        let est = truth.map(|p| r * p * 1.2 + Vec3::new(0.1, 0.2, 0.3));
        assert!(pa_mpjpe(&est, &truth) < 1e-12);
        let mut off = est;
        off[3] += Vec3::new(0.01, 0.0, 0.0);
        assert!(pa_mpjpe(&off, &truth) > 1e-4);
        assert!((auc_50mm(&[0.0; 10]) - 1.0).abs() < 0.011);
        assert_eq!(auc_50mm(&[100.0; 10]), 0.0);
        let half = auc_50mm(&[25.0; 10]);
        assert!((half - 0.5).abs() < 0.02, "{half}");
    }
}
