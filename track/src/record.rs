//! The recording's messages of one fitted set (topics: `dexrig_ipc_schema::recording`), the
//! configuration's metadata record, and the tracker's snapshots (`/fit/state`) with their
//! restore: what [`crate::tracker::Tracker::postprocess`] puts in `TrackOutput::log`.

use std::collections::BTreeMap;

use dexrig_fit::hand::HandPose;
use dexrig_ipc_schema::recording as rec;
use sha2::Digest;

use crate::foxglove_msgs as fg;
use crate::logger::{LogItem, Payload};
use crate::pipeline::Set;
use crate::tracker::{from_xyzw_t, xyzw_t, TrackOutput, Tracker, TrackerError};
use dexrig_recording::{FitHand, FitObject, FitPoses, FitQuality};

const HAND_COLOR: [f64; 4] = [0.95, 0.75, 0.6, 0.8];
const OBJECT_COLOR: [f64; 4] = [0.3, 0.6, 0.95, 0.8];

pub use dexrig_recording::{FitState as Snapshot, FitStateHand as SnapshotHand};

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
fn config_metadata(t: &Tracker<'_>, set: &Set) -> mcap::records::Metadata {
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
    config_record(t.cfg, t.flags(), &units)
}

/// The `dexrig.config` metadata record: the configuration's text, base folder, path and
/// flags, each mesh by path and hash, and each camera's depth unit (m per count). The daemon
/// writes it at the head of every file; `dexrig import-dexycb` writes it into a raw recording.
pub fn config_record(
    cfg: &crate::config::Resolved,
    flags: crate::pipeline::PipelineFlags,
    depth_units: &[(String, f32)],
) -> mcap::records::Metadata {
    let mut m = BTreeMap::new();
    m.insert(rec::CONFIG_KEY_TOML.to_owned(), cfg.text.clone());
    m.insert(
        rec::CONFIG_KEY_BASE.to_owned(),
        cfg.base_dir.display().to_string(),
    );
    m.insert(rec::CONFIG_KEY_PATH.to_owned(), cfg.path.clone());
    m.insert(rec::CONFIG_KEY_FLAGS.to_owned(), flags.to_args());
    for o in &cfg.objects {
        let path = o
            .mesh_path
            .as_ref()
            .map_or_else(|| "builtin".to_owned(), |p| p.display().to_string());
        m.insert(
            format!("{}{}", rec::CONFIG_KEY_MESH, o.name),
            format!("{path} {}", mesh_hash(o)),
        );
    }
    for (serial, unit) in depth_units {
        m.insert(
            format!("{}{serial}", rec::CONFIG_KEY_DEPTH_UNIT),
            unit.to_string(),
        );
    }
    mcap::records::Metadata {
        name: rec::CONFIG_METADATA.to_owned(),
        metadata: m,
    }
}

/// Appends one set's recording to `out.log`.
#[allow(clippy::too_many_lines)]
pub fn set_messages(t: &mut Tracker<'_>, set: &Set, out: &mut TrackOutput, received: u64) {
    let cfg = t.cfg;
    let unix = |mono: u64| (mono as i128 + i128::from(t.offset_ns)).max(0) as u64;
    let capture_unix = unix(set.capture_ns);
    let log_unix = unix(received);
    let item = |topic: String, payload: Payload| LogItem {
        topic,
        log_ns: log_unix,
        publish_ns: capture_unix,
        capture_mono_ns: None,
        payload,
    };
    let log = &mut out.log;
    if !t.metadata_sent {
        t.metadata_sent = true;
        log.push(item(
            format!("metadata:{}", rec::CONFIG_METADATA),
            Payload::Metadata(config_metadata(t, set)),
        ));
    }
    // Calibration and camera transforms: at start and once a second.
    let t_start = set.complete_ns.max(set.capture_ns);
    if t.last_static_log == 0 || t_start.saturating_sub(t.last_static_log) > 1_000_000_000 {
        t.last_static_log = t_start.max(1);
        static_messages(t, capture_unix, &item, log);
    }
    if cfg.logging.depth
        && set
            .sequence
            .is_multiple_of(u64::from(cfg.logging.depth_every))
    {
        for a in set.frames.iter().flatten() {
            let h = &a.frame.header;
            let serial = &t.serials[a.camera];
            log.push(LogItem {
                topic: rec::depth_topic(serial),
                log_ns: unix(a.receive_ns),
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
    if cfg.logging.points {
        log.push(item(
            rec::FIT_POINTS.into(),
            Payload::PointCloud(fg::point_cloud(&t.cloud, capture_unix)),
        ));
    }
    let r = &out.report;
    let mut tfs: Vec<_> = cfg
        .objects
        .iter()
        .zip(&r.objects)
        .filter_map(|(o, p)| {
            p.map(|p| fg::transform("world", &format!("object/{}", o.name), &p, capture_unix))
        })
        .collect();
    if let Some(j) = &t.joint {
        let root = dexrig_fit::hand::hand_root_pose(&j.hand.shaped, &j.hand.pose);
        tfs.push(fg::transform("world", "hand", &root, capture_unix));
        if cfg.logging.scene {
            log.push(item(
                rec::FIT_SCENE.into(),
                Payload::Scene(foxglove::schemas::SceneUpdate {
                    deletions: Vec::new(),
                    entities: vec![fg::mesh_entity(
                        "hand",
                        "world",
                        &j.hand.posed.vertices,
                        &j.hand.model.faces,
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
    let poses = poses_json(t, set, out, capture_unix);
    out.log.push(LogItem {
        topic: rec::FIT_POSES.into(),
        log_ns: log_unix,
        publish_ns: capture_unix,
        capture_mono_ns: Some(set.capture_ns),
        payload: Payload::Json {
            schema_name: rec::POSES_SCHEMA_NAME,
            schema: dexrig_recording::poses_schema(),
            text: poses,
        },
    });
    if let Some(truth) = t.truth() {
        let tj = serde_json::to_string(&rec::TruthJson::from_message(truth)).unwrap_or_default();
        out.log.push(item(
            rec::TRUTH_POSES.into(),
            Payload::Json {
                schema_name: rec::TRUTH_SCHEMA_NAME,
                schema: dexrig_recording::truth_schema(),
                text: tj,
            },
        ));
    }
    let every_ns = (cfg.logging.snapshot_s * 1e9) as u64;
    if t.last_snapshot_ns
        .is_none_or(|s| set.capture_ns.saturating_sub(s) >= every_ns)
    {
        t.last_snapshot_ns = Some(set.capture_ns);
        let snap = t.snapshot(set.sequence, capture_unix);
        if let Ok(text) = serde_json::to_string(&snap) {
            out.log.push(item(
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
    t: &Tracker<'_>,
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
            .zip(&t.models.sdfs)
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
fn poses_json(t: &Tracker<'_>, set: &Set, out: &TrackOutput, capture_unix: u64) -> String {
    let cfg = t.cfg;
    let r = &out.report;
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
    let hand = match (&t.joint, &r.keypoints, &r.hand_fit) {
        (Some(j), Some(kp), Some(hf)) => Some(FitHand {
            params: j.hand.pose.to_params().to_vec(),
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
        hand_state: dexrig_ipc_schema::hand_state_name(out.pose.hand_state).to_owned(),
        hand_shape: t.shape.report().clone(),
        fit_ms: r.fit_ms,
        points: r.fusion.points,
        budget_points: Some(r.work.points),
        max_passes: Some(r.work.passes),
        passes: r.passes,
        worker_taken: Some(r.worker_taken.map(str::to_owned)),
        detect_taken: t.detects().then_some(r.detect_taken),
    };
    serde_json::to_string(&poses).unwrap_or_default()
}

impl Tracker<'_> {
    /// The state to start again from after set `sequence`.
    pub fn snapshot(&self, sequence: u64, capture_unix_ns: u64) -> Snapshot {
        let objects = self
            .poses_now()
            .iter()
            .map(|p| p.map(|p| xyzw_t(&p)))
            .collect();
        let hand = match (&self.joint, self.hand_init()) {
            (Some(j), _) => Some(SnapshotHand {
                params: j.hand.pose.to_params().to_vec(),
                tracked: true,
            }),
            (None, Some(h)) => Some(SnapshotHand {
                params: h.to_params().to_vec(),
                tracked: false,
            }),
            (None, None) => None,
        };
        Snapshot {
            sequence,
            capture_unix_ns,
            objects,
            hand,
            hand_shape: self.shape.report().clone(),
        }
    }

    /// Starts from `s`: the objects at its poses, the hand (if it had one) at its pose with
    /// its shape; the joint tracker is built on the next set.
    ///
    /// # Errors
    /// A snapshot of another configuration (object count, hand parameters).
    pub fn restore(&mut self, s: &Snapshot) -> Result<(), TrackerError> {
        if s.objects.len() != self.cfg.objects.len() {
            return Err(TrackerError::Snapshot(format!(
                "{} objects, the configuration has {}",
                s.objects.len(),
                self.cfg.objects.len()
            )));
        }
        let hand = match &s.hand {
            Some(h) => {
                let p: [f64; 51] = h.params.as_slice().try_into().map_err(|_| {
                    TrackerError::Snapshot(format!(
                        "hand.params has {} values, not 51",
                        h.params.len()
                    ))
                })?;
                Some(HandPose::from_params(&p))
            }
            None => None,
        };
        let objects = s
            .objects
            .iter()
            .map(|p| p.as_ref().and_then(from_xyzw_t))
            .collect();
        self.restore_state(objects, hand, s.hand_shape.clone());
        Ok(())
    }
}
