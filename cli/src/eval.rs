//! `dexrig eval FIT.mcap [--truth RAW.mcap] [--json] [--plot out.png]`: a fitted recording
//! scored against its truth with the community's metrics ([`dexrig_eval`]: ADD, ADD-S and
//! their YCB-Video AUC, recall at 10 % of the diameter, BOP's MSSD, MSPD and VSD recalls and
//! AR; MPJPE, PA-MPJPE and the PCK AUC of dex-ycb-toolkit's HPE evaluation), per model, for
//! the recording (one sequence), and over time.
//!
//! **What is scored** (the independent reference, `tests/py/eval_recording.py`, reads the
//! files itself with the same rules):
//! - the sets: the `/fit/poses` of FIT in file order; the truth: the `/truth/poses` of RAW
//!   (default: FIT), by frame slot, the last one of a slot;
//! - object `k` of a set against truth `objects[k]`, when the truth is not the "no pose"
//!   `[0, 0, 0, 1, 0, 0, 0]` and the set has an estimate (sets with truth but no estimate are
//!   counted as `missed`, not scored);
//! - the model: the mesh file of the recorded configuration (`dexrig.config`), its vertices
//!   and faces as the file lists them (not the tracker's repaired copy); its symmetries from
//!   `--models-info` (BOP's `models_info.json`, by `ycb_id`; none without it); diameter = the
//!   largest vertex distance;
//! - the cameras: the configuration's; the observed depth for VSD: FIT's
//!   `/cam/<serial>/depth` of the set (none: `vsd_recall` and `bop_ar` are `null`);
//! - the hand: the set's 21 keypoints against truth keypoints that are not all zero.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use dexrig_eval::vsd::OwnedDepth;
use dexrig_eval::{
    evaluate_hand, evaluate_object, CameraSpec, DepthStore, HandFrame, HandReport, ObjectFrame,
    ObjectFrameErrors, ObjectModel, ObjectReport,
};
use dexrig_ipc_schema::recording::Topic;

use crate::fitted::{self, Item};

/// "No pose" in a DexYCB `pose_y` (and dexrig's truth): an unannotated object.
const NO_POSE: [f64; 7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];

/// The command's arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// The fitted recording (`dexrig fit` or `dexrig-fitd` output).
    pub recording: PathBuf,
    /// The recording holding the truth (default: the fitted recording's own /truth/poses).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Also write a PNG: error over time per model, and the hand's PCK curve.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Replace an existing --plot file.
    #[arg(long)]
    pub force: bool,
    /// Skip VSD (it needs every scored set's depth in memory: 0.6 MB per camera and set).
    #[arg(long)]
    pub no_vsd: bool,
    /// The objects' symmetries: a BOP `models_info.json` (keys: the objects' `ycb_id`;
    /// `symmetries_discrete`: 4×4 row-major with t in mm; `symmetries_continuous`: `axis`,
    /// `offset` in mm), in the frame of the recording's meshes. Without it no object is
    /// symmetric.
    #[arg(long)]
    pub models_info: Option<PathBuf>,
}

/// Reads and checks `--models-info` (a regular file of at most
/// [`dexrig_eval::MAX_MODELS_INFO_BYTES`], read through [`dexrig_files`]; every object's
/// symmetries rigid and their counts capped: [`dexrig_eval::parse_models_info`]); none
/// without the flag. Done first, before the recordings are read.
fn models_info(path: Option<&Path>) -> anyhow::Result<dexrig_eval::ModelsInfo> {
    let Some(p) = path else {
        return Ok(dexrig_eval::ModelsInfo::default());
    };
    let text = dexrig_files::read_to_string_capped(
        p,
        dexrig_eval::MAX_MODELS_INFO_BYTES,
        "--models-info (a BOP models_info.json)",
    )?;
    Ok(dexrig_eval::parse_models_info(
        &text,
        &p.display().to_string(),
    )?)
}

/// One object's figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ObjectResult {
    /// The metrics.
    #[serde(flatten)]
    pub report: ObjectReport,
    /// Sets with truth but no estimate (not scored).
    pub missed: usize,
}

/// The hand's figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HandResult {
    /// The metrics.
    #[serde(flatten)]
    pub report: HandReport,
    /// Sets with true keypoints but no tracked hand (not scored).
    pub missed: usize,
}

/// Errors over time.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Series {
    /// Per object: (frame slot, ADD-S mm) of each scored set.
    pub objects: BTreeMap<String, Vec<(u64, f64)>>,
    /// The hand: (frame slot, MPJPE mm).
    pub hand: Vec<(u64, f64)>,
    /// The hand's PCK curve (threshold mm, fraction), absolute.
    pub pck: Vec<(f64, f64)>,
}

/// What `dexrig eval --json` prints.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalReport {
    /// The fitted recording.
    pub recording: String,
    /// Where the truth came from.
    pub truth: String,
    /// `/fit/poses` sets read.
    pub sets: usize,
    /// Per object (the configuration's names).
    pub objects: BTreeMap<String, ObjectResult>,
    /// The hand, when any set was scored.
    pub hand: Option<HandResult>,
    /// Errors over time.
    pub series: Series,
}

fn cameras_of(cfg: &dexrig_track::config::Resolved) -> Vec<CameraSpec> {
    cfg.cameras
        .iter()
        .map(|c| {
            let q = c.pose.rotation.coords;
            let t = c.pose.translation.vector;
            CameraSpec {
                serial: c.serial.clone(),
                fx: c.intrinsics.fx,
                fy: c.intrinsics.fy,
                cx: c.intrinsics.cx,
                cy: c.intrinsics.cy,
                width: c.intrinsics.width,
                height: c.intrinsics.height,
                t_world_camera: [q.x, q.y, q.z, q.w, t.x, t.y, t.z],
            }
        })
        .collect()
}

/// Each scored set's depth (FIT's `/cam/<serial>/depth`, matched to the set by the image's
/// `timestamp` = the set's capture time).
fn depth_of(path: &Path, slots: &BTreeMap<u64, u64>) -> anyhow::Result<DepthStore> {
    let mut store = DepthStore::new();
    let name = path.display().to_string();
    let cut = fitted::stream(path, &|t| matches!(t, Topic::Depth(_)), &mut |item| {
        let Item::Message {
            topic: Topic::Depth(serial),
            data,
            ..
        } = item
        else {
            return Ok(());
        };
        let Ok(img) = dexrig_recording::depth::decode(data) else {
            return Ok(());
        };
        let Some(slot) = img.timestamp_ns.and_then(|t| slots.get(&t)).copied() else {
            return Ok(());
        };
        let data = img.depth;
        store.insert(
            slot,
            serial,
            OwnedDepth::Millimetres {
                width: img.width,
                height: img.height,
                data,
            },
        );
        Ok(())
    })?;
    if let Some(c) = cut {
        eprintln!("{name}: warning: {c}; the rest of the depth was read");
    }
    Ok(store)
}

/// Scores the recording.
///
/// # Errors
/// The recording is not a fitted dexrig recording, its configuration does not load, or it
/// has no truth.
pub fn run(a: &EvalArgs) -> anyhow::Result<EvalReport> {
    let info = models_info(a.models_info.as_deref())?;
    let f = fitted::read(&a.recording, a.truth.as_deref())?;
    if f.truth.is_empty() {
        bail!(
            "{}: no /truth/poses: nothing to score against (give --truth RAW.mcap)",
            f.truth_path
        );
    }
    let cameras = cameras_of(&f.config);
    // Per object: the scored frames and the misses.
    let mut objects: Vec<(Vec<ObjectFrame>, usize)> =
        f.config.objects.iter().map(|_| (Vec::new(), 0)).collect();
    let mut hand_frames = Vec::new();
    let mut hand_missed = 0usize;
    let mut scored_slots = BTreeMap::new();
    for s in &f.sets {
        let Some(t) = f.truth.get(&s.frame_slot) else {
            continue;
        };
        for (k, (frames, missed)) in objects.iter_mut().enumerate() {
            let Some(gt) = t
                .objects
                .get(k)
                .and_then(|g| <[f64; 7]>::try_from(g.as_slice()).ok())
            else {
                continue;
            };
            if gt == NO_POSE {
                continue;
            }
            match s
                .objects
                .get(k)
                .and_then(|o| o.pose_xyzw_t.as_deref())
                .and_then(|v| <[f64; 7]>::try_from(v).ok())
            {
                Some(est) => {
                    frames.push(ObjectFrame {
                        frame_slot: s.frame_slot,
                        est,
                        gt,
                    });
                    scored_slots.insert(s.capture_unix_ns, s.frame_slot);
                }
                None => *missed += 1,
            }
        }
        let gt_kp = &t.keypoints;
        if gt_kp.len() == 21 && gt_kp.iter().any(|k| k.iter().any(|v| *v != 0.0)) {
            match s.hand.as_ref().filter(|h| h.keypoints.len() == 21) {
                Some(h) => hand_frames.push(HandFrame {
                    frame_slot: s.frame_slot,
                    est: h.keypoints.clone(),
                    gt: gt_kp.clone(),
                }),
                None => hand_missed += 1,
            }
        }
    }
    let depth = if a.no_vsd {
        DepthStore::new()
    } else {
        depth_of(&a.recording, &scored_slots)?
    };
    let mut out = BTreeMap::new();
    let mut series = Series::default();
    for (spec, (frames, missed)) in f.config.objects.iter().zip(&objects) {
        let (vertices, faces) = match &spec.mesh_path {
            Some(p) => dexrig_fit::mesh::load_mesh_points(p, spec.units)
                .with_context(|| format!("object {}", spec.name))?,
            None => (spec.mesh.vertices().to_vec(), spec.mesh.faces().to_vec()),
        };
        let points: Vec<[f64; 3]> = vertices.iter().map(|v| [v.x, v.y, v.z]).collect();
        let model = ObjectModel {
            diameter_m: dexrig_eval::diameter_m(&points),
            points,
            faces,
            symmetries: info.symmetries(spec.ycb_id),
        };
        let ev = evaluate_object(&model, &cameras, frames, &depth)
            .with_context(|| format!("object {}", spec.name))?;
        series.objects.insert(
            spec.name.clone(),
            ev.frames
                .iter()
                .map(|e: &ObjectFrameErrors| (e.frame_slot, e.add_s_mm))
                .collect(),
        );
        out.insert(
            spec.name.clone(),
            ObjectResult {
                report: ev.report,
                missed: *missed,
            },
        );
    }
    let hand = if hand_frames.is_empty() {
        None
    } else {
        let ev = evaluate_hand(&hand_frames).context("hand")?;
        series.hand = ev
            .frames
            .iter()
            .map(|e| (e.frame_slot, e.mpjpe_mm))
            .collect();
        series.pck = ev
            .absolute
            .pck
            .x
            .iter()
            .copied()
            .zip(ev.absolute.pck.y.iter().copied())
            .collect();
        Some(HandResult {
            report: ev.report,
            missed: hand_missed,
        })
    };
    let report = EvalReport {
        recording: f.path.clone(),
        truth: f.truth_path.clone(),
        sets: f.sets.len(),
        objects: out,
        hand,
        series,
    };
    Ok(report)
}

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "-".into()
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), num)
}

/// The report for a person: one table row per object, then the hand.
pub fn print(r: &EvalReport) {
    println!(
        "dexrig eval: {} ({} sets) against the truth of {}",
        r.recording, r.sets, r.truth
    );
    println!(
        "{:<24} {:>6} {:>6} {:>8} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
        "object",
        "frames",
        "missed",
        "ADD mm",
        "ADD-S mm",
        "AUC",
        "AUC-S",
        "<10%d",
        "MSSD",
        "MSPD",
        "VSD",
        "AR",
        "S<10%d"
    );
    for (name, o) in &r.objects {
        let x = &o.report;
        println!(
            "{:<24} {:>6} {:>6} {:>8} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
            name,
            x.frames,
            o.missed,
            num(x.add_mm),
            num(x.add_s_mm),
            num(x.auc_add),
            num(x.auc_add_s),
            num(x.recall_add_10pct),
            num(x.mssd_recall),
            num(x.mspd_recall),
            opt(x.vsd_recall),
            opt(x.bop_ar),
            num(x.recall_add_s_10pct),
        );
    }
    match &r.hand {
        Some(h) => println!(
            "hand: {} frames ({} missed): MPJPE {} mm, PA-MPJPE {} mm, AUC(0-50 mm) {}, PA AUC {}",
            h.report.frames,
            h.missed,
            num(h.report.mpjpe_mm),
            num(h.report.pa_mpjpe_mm),
            num(h.report.auc_50mm),
            num(h.report.pa_auc_50mm)
        ),
        None => println!("hand: no set with both a tracked hand and true keypoints"),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    /// `--models-info` naming a FIFO, `/dev/zero` or a directory (a FIFO blocked and
    /// `/dev/zero` grew to gigabytes before), a file with a 2·I "symmetry", and one with
    /// 100,000 continuous symmetries (which hung eval): each refused at once, naming the file.
    #[test]
    fn unusable_models_info_is_refused_at_the_door() {
        let dir = std::env::temp_dir().join(format!("dexrig-eval-mi-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("mi.fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        let two_i = dir.join("two_i.json");
        std::fs::write(
            &two_i,
            r#"{"2": {"symmetries_discrete": [[2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1]]}}"#,
        )
        .unwrap();
        let many = dir.join("many.json");
        let one = r#"{"axis": [0, 0, 1], "offset": [0, 0, 0]}"#;
        std::fs::write(
            &many,
            format!(
                r#"{{"2": {{"symmetries_continuous": [{}]}}}}"#,
                vec![one; 100_000].join(",")
            ),
        )
        .unwrap();
        for (p, needle) in [
            (fifo.clone(), "a FIFO"),
            (PathBuf::from("/dev/zero"), "a character device"),
            (dir.clone(), "a directory"),
            (two_i, "not orthonormal"),
            (many, "100000 symmetries_continuous"),
        ] {
            let e = format!("{:#}", models_info(Some(&p)).unwrap_err());
            assert!(
                e.contains(&p.display().to_string()) && e.contains(needle),
                "{e}"
            );
        }
        let ok = dir.join("ok.json");
        std::fs::write(
            &ok,
            r#"{"2": {"symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]}}"#,
        )
        .unwrap();
        assert_eq!(models_info(Some(&ok)).unwrap().symmetries(Some(2)).len(), 2);
        assert!(models_info(None).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).ok();
    }
}
