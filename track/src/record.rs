//! The recording's messages of one fitted set (topics: `dexrig_contract::recording`), the
//! configuration's metadata record, and the tracker's snapshots (`/fit/state`).
//!
//! A [`Recorder`] owns what it records over a run (whether the metadata went out, when the
//! static messages and the last snapshot were logged) and reads the tracker through a
//! [`TrackerView`], which [`crate::tracker::Tracker::postprocess`] lends it with the set's
//! [`SetReport`] and published poses: it never reaches into the tracker.

use dexrig_contract::recording as rec;
use dexrig_contract::{PoseMessage, TruthMessage};
use dexrig_fit::joint::HandState;
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::sdf::MeshSdf;
use dexrig_recording::foxglove_msgs as fg;
use dexrig_recording::logger::{LogItem, Payload};
use dexrig_recording::{ConfigMetadata, FitHand, FitObject, FitPoses, FitQuality, HandShapeReport};
use sha2::Digest;

use crate::config::Resolved;
use crate::set::SetReport;
use crate::set::{PipelineFlags, Set};

const HAND_COLOR: [f64; 4] = [0.95, 0.75, 0.6, 0.8];
const OBJECT_COLOR: [f64; 4] = [0.3, 0.6, 0.95, 0.8];

pub use dexrig_recording::{FitState as Snapshot, FitStateHand as SnapshotHand};

/// A pose as `[qx, qy, qz, qw, tx, ty, tz]` (the wire and recording layout).
pub fn xyzw_t(p: &Pose) -> [f64; 7] {
    let q = p.rotation.coords;
    let t = p.translation.vector;
    [q.x, q.y, q.z, q.w, t.x, t.y, t.z]
}

/// The inverse of [`xyzw_t`]; `None` for a zero or non-finite quaternion.
pub fn from_xyzw_t(a: &[f64; 7]) -> Option<Pose> {
    let q = nalgebra::Quaternion::new(a[3], a[0], a[1], a[2]);
    if !(q.norm().is_finite() && q.norm() > 1e-9) {
        return None;
    }
    Some(Pose::from_parts(
        nalgebra::Translation3::new(a[4], a[5], a[6]),
        nalgebra::UnitQuaternion::from_quaternion(q),
    ))
}

/// SHA-256 of `bytes`, as `sha256:<hex>`.
pub fn sha256(bytes: &[u8]) -> String {
    let d = sha2::Sha256::digest(bytes);
    let hex: String = d.iter().map(|b| format!("{b:02x}")).collect();
    format!("sha256:{hex}")
}

/// A mesh's content hash: of the file it was read from, or, built in, of its vertices and
/// faces.
pub fn mesh_hash(o: &crate::config::ObjectSpec) -> String {
    if let Some(bytes) = o.mesh_path.as_ref().and_then(|p| std::fs::read(p).ok()) {
        return sha256(&bytes);
    }
    let mut bytes = Vec::new();
    for v in o.mesh.vertices() {
        for c in v.iter() {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
    }
    for f in o.mesh.faces() {
        for i in f {
            bytes.extend_from_slice(&i.to_le_bytes());
        }
    }
    sha256(&bytes)
}

/// The configuration's metadata record (`dexrig.config`) of a recording made from `set`'s
/// cameras: see [`config_record`], with each camera's depth unit from the set's headers.
fn config_metadata(t: &TrackerView<'_>, set: &Set) -> mcap::records::Metadata {
    let units: Vec<(String, f32)> = set
        .frames
        .iter()
        .flatten()
        .filter_map(|a| {
            t.serials
                .get(a.camera)
                .map(|s| (s.clone(), a.frame.header.depth_unit_m))
        })
        .collect();
    config_record(t.cfg, t.flags, &units)
}

/// The `dexrig.config` metadata record: the configuration's text, base folder, path and
/// flags, each mesh by path and hash, and each camera's depth unit (m per count). The daemon
/// writes it at the head of every file; `dexrig import-dexycb` writes it into a raw recording.
pub fn config_record(
    cfg: &Resolved,
    flags: PipelineFlags,
    depth_units: &[(String, f32)],
) -> mcap::records::Metadata {
    ConfigMetadata {
        toml: Some(cfg.text.clone()),
        base_dir: Some(cfg.base_dir.display().to_string()),
        path: Some(cfg.path.clone()),
        flags: Some(flags.to_args()),
        meshes: cfg
            .objects
            .iter()
            .map(|o| {
                let path = o
                    .mesh_path
                    .as_ref()
                    .map_or_else(|| "builtin".to_owned(), |p| p.display().to_string());
                (o.name.clone(), format!("{path} {}", mesh_hash(o)))
            })
            .collect(),
        depth_units: depth_units
            .iter()
            .map(|(serial, unit)| (serial.clone(), unit.to_string()))
            .collect(),
    }
    .to_record()
}

/// What the [`Recorder`] reads of the tracker after one set: borrowed, read-only, lent by
/// [`crate::tracker::Tracker::postprocess`].
pub struct TrackerView<'a> {
    /// The configuration.
    pub cfg: &'a Resolved,
    /// The command-line flags (kept in the metadata record).
    pub flags: PipelineFlags,
    /// Camera serials, in the set's camera order.
    pub serials: &'a [String],
    /// Per object (configuration order): its mesh's distance (m, object frame).
    pub object_sdfs: &'a [MeshSdf],
    /// The set's fused cloud (m, world).
    pub cloud: &'a [Vec3],
    /// The hand, while the joint tracker holds it (pose, posed mesh, model).
    pub hand: Option<&'a HandState>,
    /// The truth of the set (simulated sources).
    pub truth: Option<&'a TruthMessage>,
    /// The subject's hand shape estimate.
    pub shape: &'a HandShapeReport,
    /// Whether the object detector runs.
    pub detects: bool,
    /// The set's results.
    pub report: &'a SetReport,
    /// The poses as published.
    pub pose: &'a PoseMessage,
    /// The tracker's state after the set, when [`Recorder::snapshot_due`] said so.
    pub snapshot: Option<Snapshot>,
}

/// The recording of a run: what it has logged so far, and the clock offset it stamps with.
#[derive(Debug, Clone)]
pub struct Recorder {
    /// Unix time − monotonic time (ns), read once at the start.
    offset_ns: i64,
    /// The configuration's metadata record went out.
    metadata_sent: bool,
    /// When the calibration and meshes were last logged (monotonic ns; 0: never).
    last_static_log: u64,
    /// The capture time of the last `/fit/state` snapshot (monotonic ns).
    last_snapshot_ns: Option<u64>,
}

impl Recorder {
    /// A recorder stamping Unix times as monotonic + `offset_ns` (ns).
    #[must_use]
    pub fn new(offset_ns: i64) -> Self {
        Self {
            offset_ns,
            metadata_sent: false,
            last_static_log: 0,
            last_snapshot_ns: None,
        }
    }

    /// Unix time (ns) of monotonic time `mono` (ns).
    #[must_use]
    pub fn unix_ns(&self, mono: u64) -> u64 {
        (i128::from(mono) + i128::from(self.offset_ns)).max(0) as u64
    }

    /// Whether `set` is due a `/fit/state` snapshot (every `logging.snapshot_s`, the first
    /// set included).
    #[must_use]
    pub fn snapshot_due(&self, cfg: &Resolved, set: &Set) -> bool {
        let every_ns = (cfg.logging.snapshot_s * 1e9) as u64;
        self.last_snapshot_ns
            .is_none_or(|s| set.capture_ns.saturating_sub(s) >= every_ns)
    }

    /// Appends one set's recording to `log`: the metadata record (first set), calibration
    /// and meshes (once a second), depth (every `logging.depth_every` sets), the cloud, `/tf`,
    /// the hand's mesh, `/fit/poses`, `/truth/poses` and the snapshot. `received` is the
    /// newest frame's arrival (monotonic ns).
    pub fn record(
        &mut self,
        t: &TrackerView<'_>,
        set: &Set,
        received: u64,
        log: &mut Vec<LogItem>,
    ) {
        let cfg = t.cfg;
        let capture_unix = self.unix_ns(set.capture_ns);
        let log_unix = self.unix_ns(received);
        let item = |topic: String, payload: Payload| LogItem {
            topic,
            log_ns: log_unix,
            publish_ns: capture_unix,
            capture_mono_ns: None,
            payload,
        };
        if !self.metadata_sent {
            self.metadata_sent = true;
            log.push(item(
                format!("metadata:{}", rec::CONFIG_METADATA),
                Payload::Metadata(config_metadata(t, set)),
            ));
        }
        // Calibration and camera transforms: at start and once a second.
        let t_start = set.complete_ns.max(set.capture_ns);
        if self.last_static_log == 0 || t_start.saturating_sub(self.last_static_log) > 1_000_000_000
        {
            self.last_static_log = t_start.max(1);
            static_messages(t, capture_unix, &item, log);
        }
        if cfg.logging.depth
            && set
                .sequence
                .is_multiple_of(u64::from(cfg.logging.depth_every))
        {
            self.depth_messages(t, set, capture_unix, log);
        }
        if cfg.logging.points {
            log.push(item(
                rec::FIT_POINTS.into(),
                Payload::PointCloud(fg::point_cloud(t.cloud, capture_unix)),
            ));
        }
        pose_messages(t, capture_unix, &item, log);
        log.push(LogItem {
            topic: rec::FIT_POSES.into(),
            log_ns: log_unix,
            publish_ns: capture_unix,
            capture_mono_ns: Some(set.capture_ns),
            payload: Payload::Json {
                schema_name: rec::POSES_SCHEMA_NAME,
                schema: dexrig_recording::poses_schema(),
                text: poses_json(t, set, capture_unix),
            },
        });
        if let Some(truth) = t.truth {
            let tj =
                serde_json::to_string(&rec::TruthJson::from_message(truth)).unwrap_or_default();
            log.push(item(
                rec::TRUTH_POSES.into(),
                Payload::Json {
                    schema_name: rec::TRUTH_SCHEMA_NAME,
                    schema: dexrig_recording::truth_schema(),
                    text: tj,
                },
            ));
        }
        if let Some(snap) = &t.snapshot {
            self.last_snapshot_ns = Some(set.capture_ns);
            if let Ok(text) = serde_json::to_string(snap) {
                log.push(item(
                    rec::FIT_STATE.into(),
                    Payload::Json {
                        schema_name: rec::STATE_SCHEMA_NAME,
                        schema: dexrig_recording::state_schema(),
                        text,
                    },
                ));
            }
        }
    }

    /// Each camera's depth frame of the set, stamped with its own arrival and capture times.
    fn depth_messages(
        &self,
        t: &TrackerView<'_>,
        set: &Set,
        capture_unix: u64,
        log: &mut Vec<LogItem>,
    ) {
        for a in set.frames.iter().flatten() {
            let h = &a.frame.header;
            let serial = &t.serials[a.camera];
            log.push(LogItem {
                topic: rec::depth_topic(serial),
                log_ns: self.unix_ns(a.receive_ns),
                publish_ns: (h.host_monotonic_ns as i128 + i128::from(h.realtime_offset_ns)).max(0)
                    as u64,
                capture_mono_ns: None,
                payload: Payload::RawImage(fg::depth_image(
                    serial,
                    h.width,
                    h.height,
                    &a.frame.depth,
                    capture_unix,
                )),
            });
        }
    }
}

/// `/tf` with each posed object and the hand's root, and the hand's mesh (`/fit/scene`).
fn pose_messages(
    t: &TrackerView<'_>,
    capture_unix: u64,
    item: &dyn Fn(String, Payload) -> LogItem,
    log: &mut Vec<LogItem>,
) {
    let cfg = t.cfg;
    let mut tfs: Vec<_> = cfg
        .objects
        .iter()
        .zip(&t.report.objects)
        .filter_map(|(o, p)| {
            p.map(|p| fg::transform("world", &format!("object/{}", o.name), &p, capture_unix))
        })
        .collect();
    if let Some(h) = t.hand {
        let root = dexrig_fit::hand::hand_root_pose(&h.shaped, &h.pose);
        tfs.push(fg::transform("world", "hand", &root, capture_unix));
        if cfg.logging.scene {
            log.push(item(
                rec::FIT_SCENE.into(),
                Payload::Scene(foxglove::schemas::SceneUpdate {
                    deletions: Vec::new(),
                    entities: vec![fg::mesh_entity(
                        "hand",
                        "world",
                        &h.posed.vertices,
                        &h.model.faces,
                        HAND_COLOR,
                        capture_unix,
                    )],
                }),
            ));
        }
    }
    log.push(item(
        "/tf".into(),
        Payload::Transforms(foxglove::schemas::FrameTransforms { transforms: tfs }),
    ));
}

/// Each camera's calibration, and `/tf` with every camera and the table in the world (at
/// `unix_ns`).
pub fn calibration_messages(
    cfg: &crate::config::Resolved,
    unix_ns: u64,
    item: &dyn Fn(String, Payload) -> LogItem,
    log: &mut Vec<LogItem>,
) {
    let mut tfs = Vec::new();
    for c in &cfg.cameras {
        log.push(item(
            rec::calibration_topic(&c.serial),
            Payload::Calibration(fg::calibration(c, unix_ns)),
        ));
        tfs.push(fg::transform(
            "world",
            &format!("cam/{}", c.serial),
            &c.pose,
            unix_ns,
        ));
    }
    tfs.push(fg::transform("world", "table", &cfg.table, unix_ns));
    log.push(item(
        "/tf".into(),
        Payload::Transforms(foxglove::schemas::FrameTransforms { transforms: tfs }),
    ));
}

/// Calibration, camera and table transforms, and the object meshes.
fn static_messages(
    t: &TrackerView<'_>,
    capture_unix: u64,
    item: &dyn Fn(String, Payload) -> LogItem,
    log: &mut Vec<LogItem>,
) {
    let cfg = t.cfg;
    calibration_messages(cfg, capture_unix, item, log);
    if cfg.logging.scene {
        let entities = cfg
            .objects
            .iter()
            .zip(t.object_sdfs)
            .map(|(o, s)| {
                fg::mesh_entity(
                    &o.name,
                    &format!("object/{}", o.name),
                    s.vertices(),
                    o.mesh.faces(),
                    OBJECT_COLOR,
                    capture_unix,
                )
            })
            .collect();
        log.push(item(
            rec::FIT_SCENE.into(),
            Payload::Scene(foxglove::schemas::SceneUpdate {
                deletions: Vec::new(),
                entities,
            }),
        ));
    }
}

/// `/fit/poses` of the set.
fn poses_json(t: &TrackerView<'_>, set: &Set, capture_unix: u64) -> String {
    let cfg = t.cfg;
    let r = t.report;
    let present: Vec<&str> = (0..t.serials.len())
        .filter(|i| set.present >> i & 1 == 1)
        .map(|i| t.serials[i].as_str())
        .collect();
    let missing: Vec<&str> = set
        .missing()
        .into_iter()
        .map(|i| t.serials[i].as_str())
        .collect();
    let objects = cfg
        .objects
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let f = r.object_fits.get(k).copied().unwrap_or_default();
            FitObject {
                name: o.name.clone(),
                pose_xyzw_t: r.objects[k].map(|p| xyzw_t(&p).to_vec()),
                fit: FitQuality {
                    inliers: f.inliers,
                    rms_mm: f.rms_m * 1e3,
                    lost: r.objects_lost.get(k).copied().unwrap_or(true),
                    confidence: r.object_conf.get(k).copied().unwrap_or(0.0),
                },
            }
        })
        .collect();
    let hand = match (t.hand, &r.keypoints, &r.hand_fit) {
        (Some(h), Some(kp), Some(hf)) => Some(FitHand {
            params: h.pose.to_params().to_vec(),
            keypoints: kp.iter().map(|k| [k.x, k.y, k.z]).collect(),
            fit: FitQuality {
                inliers: hf.inliers,
                rms_mm: hf.rms_m * 1e3,
                lost: r.hand_lost,
                confidence: r.hand_conf,
            },
        }),
        _ => None,
    };
    let poses = FitPoses {
        sequence: set.sequence,
        frame_slot: r.slot,
        capture_unix_ns: capture_unix,
        cameras_present: present.iter().map(|s| (*s).to_owned()).collect(),
        cameras_missing: missing.iter().map(|s| (*s).to_owned()).collect(),
        objects,
        hand,
        hand_state: dexrig_contract::hand_state_name(t.pose.hand_state).to_owned(),
        hand_shape: t.shape.clone(),
        fit_ms: r.fit_ms,
        points: r.fusion.points,
        budget_points: Some(r.work.points),
        max_passes: Some(r.work.passes),
        passes: r.passes,
        worker_taken: Some(r.worker_taken.map(str::to_owned)),
        detect_taken: t.detects.then_some(r.detect_taken),
    };
    serde_json::to_string(&poses).unwrap_or_default()
}
