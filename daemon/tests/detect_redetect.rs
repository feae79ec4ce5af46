#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The object detector in the tracker task (lockstep, set by set, sim sets rendered
//! in-process, the YCB scene held at 1 s of the grasp: can, cracker box and drill on the table,
//! the hand approaching): a box configured a quarter turn (about a horizontal axis) from how it
//! lies is noticed by its
//! evidence checks (free space seen through, surface without depth) and re-detected; objects
//! without any pose are detected at start-up. The hand starts from its true pose through
//! `[hand] initial_params`, so no truth enters the tracker (`--init-from-truth` keeps truth,
//! not the detector). The meshes are the YCB scans when the data folder has them, else the
//! built-in stand-ins, as the sim renders them.

use std::sync::{Arc, Mutex};

use dexrig_capture::sim::{data_dir, SceneSpec, SimObjects, SimSource, SIM_YCB_OBJECTS};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fitd::pipeline::PipelineFlags;
use dexrig_ipc_schema::clock::MockClock;
use dexrig_track::fusion::fusion_for;
use dexrig_track::stats::RunStats;
use dexrig_track::tracker::{Models, TrackInput, TrackOutput, Tracker, TrackerSetup, WorkerMode};

mod support;

use support::sim_set;

/// The scene slot `hold_at(1.0)` shows.
const HELD_SLOT: u64 = 30;

/// The 8-camera sim rig with the YCB scene's objects (`initial`: their configured poses) and
/// the hand started at `hand_params`.
fn config(initial: &[Option<Pose>], hand_params: &[f64; 51]) -> dexrig_track::config::Resolved {
    let mut objects = String::new();
    for ((name, _, _, _, shape), init) in SIM_YCB_OBJECTS.iter().zip(initial) {
        let path = data_dir()
            .map(|d| d.join("ycb").join(format!("{name}.obj")))
            .filter(|p| p.is_file());
        let source = match path {
            Some(p) => format!("mesh = {:?}", std::fs::canonicalize(&p).unwrap_or(p)),
            None => format!("builtin = {shape:?}"),
        };
        objects.push_str(&format!("[[object]]\nname = {name:?}\n{source}\n"));
        if let Some(p) = init {
            let q = p.rotation.coords;
            let t = p.translation.vector;
            objects.push_str(&format!(
                "initial = {{ translation = [{:?}, {:?}, {:?}], rotation_xyzw = [{:?}, {:?}, {:?}, {:?}] }}\n",
                t.x, t.y, t.z, q.x, q.y, q.z, q.w
            ));
        }
        objects.push('\n');
    }
    let params: Vec<String> = hand_params.iter().map(|v| format!("{v:?}")).collect();
    let text = format!(
        "[cameras]\nsim = 8\nfps = 30\n\n{objects}\
         [hand]\nside = \"right\"\nestimate_shape = false\ninitial_params = [{}]\n\n\
         [solver]\nthreads = 2\n\n[logging]\nenabled = false\n",
        params.join(", ")
    );
    dexrig_track::config::parse(&text, "detect_redetect", std::path::Path::new(".")).unwrap()
}

/// Runs `sets` sets, the objects configured at `perturb[k] * truth` (`None`: no pose);
/// returns per set each object's ADD-S (mm; `None`: no pose), the run's counters, and per set
/// the box's ADD (mm; infinite without a pose).
fn run(perturb: &[Option<Pose>], sets: u64) -> (Vec<Vec<Option<f64>>>, RunStats, Vec<f64>) {
    let spec = SceneSpec {
        objects: SimObjects::Ycb,
        ..SceneSpec::default()
    };
    let mut cams: Vec<SimSource> = (0..8)
        .map(|i| {
            SimSource::with_scene(i, 30.0, true, 7, &spec)
                .unwrap()
                .hold_at(1.0)
                .unwrap()
        })
        .collect();
    let (hand, _) = cams[0].truth(0);
    let truth = cams[0].scene().object_poses(HELD_SLOT);
    assert_eq!(truth.len(), 3);
    // Perturbations in the world frame, about the object's origin.
    let initial: Vec<Option<Pose>> = perturb
        .iter()
        .zip(&truth)
        .map(|(d, t)| {
            d.map(|d| {
                let at = Pose::from_parts(t.translation, nalgebra::UnitQuaternion::identity());
                at * d * at.inverse() * t
            })
        })
        .collect();
    let cfg = config(&initial, &hand.to_params());
    let fusion = fusion_for(&cfg);
    let clock: Arc<dyn dexrig_ipc_schema::clock::Clock> = Arc::new(MockClock::new(1, 0));
    let models = Models::build(&cfg, clock.as_ref()).unwrap();
    let stats = Mutex::new(RunStats::new(8, 3));
    let mut t = Tracker::new(TrackerSetup {
        cfg: &cfg,
        flags: PipelineFlags {
            init_from_truth: false,
            ..PipelineFlags::default()
        },
        models: &models,
        fusion: &fusion,
        stats: &stats,
        clock,
        worker: WorkerMode::Lockstep,
        record: false,
    })
    .unwrap();
    let mut out = TrackOutput::default();
    let mut add_s = Vec::new();
    let mut add = Vec::new();
    for slot in 0..sets {
        let (set, _) = sim_set(&mut cams, &fusion, slot);
        t.process(
            &TrackInput {
                set: &set,
                truth: &[],
                replayed: None,
            },
            &mut out,
        );
        t.postprocess(&set, &mut out);
        add_s.push(
            (0..3)
                .map(|k| {
                    out.report.objects[k]
                        .map(|p| dexrig_fit::metrics::add_s(&models.sdfs[k], &p, &truth[k]) * 1e3)
                })
                .collect::<Vec<_>>(),
        );
        add.push(out.report.objects[1].map_or(f64::INFINITY, |p| {
            dexrig_fit::metrics::add(models.sdfs[1].vertices(), &p, &truth[1]) * 1e3
        }));
    }
    t.stop();
    drop(t);
    (add_s, stats.into_inner().unwrap(), add)
}

fn column(add_s: &[Vec<Option<f64>>], k: usize) -> Vec<Option<f64>> {
    add_s.iter().map(|s| s[k]).collect()
}

#[test]
fn a_box_configured_a_quarter_turn_off_is_redetected_by_its_evidence() {
    // About the vertical: the box's long side where its short side is (the built-in box,
    // lying flat, is then only about 10 mm off by ADD-S, and some 60 mm by ADD).
    let quarter = Pose::from_parts(
        nalgebra::Translation3::identity(),
        nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), std::f64::consts::FRAC_PI_2),
    );
    let id = Some(Pose::identity());
    let (add_s, st, add) = run(&[id, Some(quarter), id], 45);
    let bx = column(&add_s, 1);
    eprintln!("box ADD-S per set (mm): {bx:?}");
    eprintln!("box ADD per set (mm): {add:?}");
    eprintln!(
        "detections {}, re-detections {}, times {:?}",
        st.object_detections, st.object_redetections, st.object_detect_ms
    );
    assert!(
        add[0] > 30.0,
        "the box did not start wrong: ADD {:.1} mm",
        add[0]
    );
    assert!(
        st.object_redetections >= 1,
        "never re-detected: ADD {add:?}"
    );
    assert!(st.object_detections >= st.object_redetections);
    // Within 30 sets of the start it is within 10 mm ADD-S and stays there (the built-in box
    // has four symmetries, so ADD may not agree; ADD-S does); the others stay.
    let settled = bx
        .iter()
        .rposition(|e| !e.is_some_and(|e| e < 10.0))
        .map_or(0, |i| i + 1);
    assert!(
        settled <= 30,
        "within 10 mm only from set {settled}: {bx:?}"
    );
    assert!(bx.last().unwrap().is_some_and(|e| e < 2.0), "{bx:?}");
    for k in [0, 2] {
        let c = column(&add_s, k);
        assert!(
            c.iter().all(|e| e.is_some_and(|e| e < 10.0)),
            "object {k}: {c:?}"
        );
    }
}

#[test]
fn objects_without_a_pose_are_detected_at_start_up() {
    let (add_s, st, _) = run(&[None, None, None], 12);
    eprintln!("ADD-S per set (mm): {add_s:?}");
    assert!(
        st.object_detections >= 3,
        "{} detections",
        st.object_detections
    );
    assert_eq!(
        st.object_redetections, 0,
        "a start-up detection is not a re-detection"
    );
    assert!(
        st.reinits >= 3,
        "the detector's posing counts as an initialisation"
    );
    for (k, e) in add_s.last().unwrap().iter().enumerate() {
        let e = e.unwrap_or_else(|| panic!("object {k} has no pose: {add_s:?}"));
        assert!(e < 10.0, "object {k}: {add_s:?}");
    }
}
