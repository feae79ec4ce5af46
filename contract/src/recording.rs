//! The layout of a dexrig MCAP recording, in one place for the writer (the daemon) and the
//! readers (`dexrig-capture --source replay`, the tests): topic names, the schema names and
//! JSON schemas of dexrig's own topics. Frames: `world`, `cam/<serial>` (optical frame),
//! `object/<name>`, `hand`.

/// Fitted hand and object poses per frame set (JSON; its type and schema: `dexrig_recording::FitPoses`).
pub const FIT_POSES: &str = "/fit/poses";
/// The fused point cloud (foxglove.PointCloud, world frame, m).
pub const FIT_POINTS: &str = "/fit/points";
/// The posed meshes (foxglove.SceneUpdate).
pub const FIT_SCENE: &str = "/fit/scene";
/// Simulated truth per frame slot (JSON, [`TruthJson`]; its schema: `dexrig_recording::truth_schema`).
pub const TRUTH_POSES: &str = "/truth/poses";
/// The daemon's counters and latencies, once a second (JSON, `dexrig_recording::DiagStats`).
pub const DIAG_STATS: &str = "/diag/stats";
/// The tracker's state every `logging.snapshot_s` (JSON; type and schema: `dexrig_recording::FitState`): where offline
/// fitting (`dexrig fit --from-s`) can start.
pub const FIT_STATE: &str = "/fit/state";

/// The frame sets of a raw recording, one message after each set's depth (JSON,
/// [`RawSetJson`]; its schema: `dexrig_recording::raw_sets_schema`): what `dexrig import-dexycb` writes where a fitted recording has
/// `/fit/poses`, so `dexrig fit` knows which depth frames make a set.
pub const RAW_SETS: &str = "/raw/sets";

/// Name of the metadata record holding the daemon's configuration
/// ([`CONFIG_KEY_TOML`], [`CONFIG_KEY_BASE`], [`CONFIG_KEY_FLAGS`], and per mesh
/// `mesh/<object>`: `<path> sha256:<hex>`; per camera `depth_unit_m/<serial>`).
pub const CONFIG_METADATA: &str = "dexrig.config";
/// The configuration file's text, as read.
pub const CONFIG_KEY_TOML: &str = "toml";
/// The folder relative paths in it are resolved against.
pub const CONFIG_KEY_BASE: &str = "base_dir";
/// The file it was read from.
pub const CONFIG_KEY_PATH: &str = "path";
/// The daemon's flags, space-separated (`--init-from-truth`).
pub const CONFIG_KEY_FLAGS: &str = "flags";
/// Prefix of a mesh's key.
pub const CONFIG_KEY_MESH: &str = "mesh/";
/// Prefix of a camera's depth unit key.
pub const CONFIG_KEY_DEPTH_UNIT: &str = "depth_unit_m/";

/// Schema name of [`FIT_POSES`].
pub const POSES_SCHEMA_NAME: &str = "dexrig.FitPoses";
/// Schema name of [`TRUTH_POSES`].
pub const TRUTH_SCHEMA_NAME: &str = "dexrig.TruthPoses";
/// Schema name of [`DIAG_STATS`].
pub const STATS_SCHEMA_NAME: &str = "dexrig.DiagStats";
/// Schema name of [`RAW_SETS`].
pub const RAW_SETS_SCHEMA_NAME: &str = "dexrig.RawSet";
/// Schema name of [`FIT_STATE`].
pub const STATE_SCHEMA_NAME: &str = "dexrig.FitState";

/// A camera's depth images (foxglove.RawImage, 16UC1, mm).
pub fn depth_topic(serial: &str) -> String {
    format!("/cam/{serial}/depth")
}

/// A camera's intrinsics (foxglove.CameraCalibration).
pub fn calibration_topic(serial: &str) -> String {
    format!("/cam/{serial}/calibration")
}

/// What a topic of a recording is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Topic {
    /// [`depth_topic`] of a serial.
    Depth(String),
    /// [`calibration_topic`] of a serial.
    Calibration(String),
    /// [`FIT_POSES`].
    FitPoses,
    /// [`TRUTH_POSES`].
    TruthPoses,
    /// [`DIAG_STATS`].
    DiagStats,
    /// [`FIT_STATE`].
    FitState,
    /// [`RAW_SETS`].
    RawSets,
    /// Anything else.
    Other,
}

impl Topic {
    /// The kind of `topic`.
    pub fn parse(topic: &str) -> Self {
        if let Some(rest) = topic.strip_prefix("/cam/") {
            if let Some(s) = rest.strip_suffix("/depth") {
                return Topic::Depth(s.to_owned());
            }
            if let Some(s) = rest.strip_suffix("/calibration") {
                return Topic::Calibration(s.to_owned());
            }
        }
        match topic {
            FIT_POSES => Topic::FitPoses,
            TRUTH_POSES => Topic::TruthPoses,
            DIAG_STATS => Topic::DiagStats,
            FIT_STATE => Topic::FitState,
            RAW_SETS => Topic::RawSets,
            _ => Topic::Other,
        }
    }
}

/// `/truth/poses` as JSON (the writer, the daemon, and the readers share it): the frame slot,
/// the hand's 51 parameters, its 21 keypoints (m, world), and per object `[qx, qy, qz, qw, tx,
/// ty, tz]` (m, world).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "schema", schemars(title = "dexrig.TruthPoses"))]
pub struct TruthJson {
    /// The frame slot it belongs to.
    pub frame_slot: u64,
    /// Hand pose: 51 parameters.
    pub hand_params: Vec<f64>,
    /// The 21 keypoints (m, world).
    pub keypoints: Vec<[f64; 3]>,
    /// Object poses `T_world_object`.
    pub objects: Vec<Vec<f64>>,
}

/// Why a `/truth/poses` message is not a truth message.
#[derive(Debug, thiserror::Error)]
pub enum TruthJsonError {
    /// Not the JSON of [`TruthJson`].
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// A field of the wrong length.
    #[error("{field}: {got} values; expected {want}")]
    Length {
        /// The field (`hand_params`, `keypoints`, `objects[k]`).
        field: String,
        /// Its length.
        got: usize,
        /// The length it must have.
        want: usize,
    },
}

impl TruthJson {
    /// The JSON of a truth message.
    pub fn from_message(t: &crate::TruthMessage) -> Self {
        let n = usize::from(t.object_count).min(t.object_poses.len());
        Self {
            frame_slot: t.frame_slot,
            hand_params: t.hand_params.to_vec(),
            keypoints: t.keypoints.to_vec(),
            objects: t.object_poses[..n].iter().map(|p| p.to_vec()).collect(),
        }
    }

    /// The truth message (at most [`crate::MAX_TRUTH_OBJECTS`] objects).
    ///
    /// # Errors
    /// Not 51 hand parameters, not 21 keypoints, or an object pose that is not 7 numbers.
    pub fn to_message(&self) -> Result<crate::TruthMessage, TruthJsonError> {
        let len = |field: &str, got: usize, want: usize| TruthJsonError::Length {
            field: field.to_owned(),
            got,
            want,
        };
        let hand_params: [f64; 51] = self
            .hand_params
            .as_slice()
            .try_into()
            .map_err(|_| len("hand_params", self.hand_params.len(), 51))?;
        let keypoints: [[f64; 3]; 21] = self
            .keypoints
            .as_slice()
            .try_into()
            .map_err(|_| len("keypoints", self.keypoints.len(), 21))?;
        let mut object_poses = [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]; crate::MAX_TRUTH_OBJECTS];
        for (k, (p, o)) in object_poses.iter_mut().zip(&self.objects).enumerate() {
            *p = o
                .as_slice()
                .try_into()
                .map_err(|_| len(&format!("objects[{k}]"), o.len(), 7))?;
        }
        Ok(crate::TruthMessage {
            magic: crate::SCHEMA_MAGIC,
            version: crate::SCHEMA_VERSION,
            object_count: self.objects.len().min(crate::MAX_TRUTH_OBJECTS) as u16,
            frame_slot: self.frame_slot,
            hand_params,
            keypoints,
            object_poses,
        })
    }
}

/// A `/truth/poses` JSON text as a truth message.
///
/// # Errors
/// See [`TruthJsonError`].
pub fn parse_truth(text: &[u8]) -> Result<crate::TruthMessage, TruthJsonError> {
    serde_json::from_slice::<TruthJson>(text)?.to_message()
}

/// One `/raw/sets` message.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "schema", schemars(title = "dexrig.RawSet"))]
pub struct RawSetJson {
    /// The set's number, from 0.
    pub sequence: u64,
    /// The frame slot (the source's frame index).
    pub frame_slot: u64,
    /// Capture time (ns since the Unix epoch): the depth messages' `publish_time`.
    pub capture_unix_ns: u64,
    /// Serials whose depth precedes this message.
    pub cameras_present: Vec<String>,
    /// Serials without depth in this set.
    pub cameras_missing: Vec<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_parse_back_to_what_wrote_them() {
        assert_eq!(Topic::parse(&depth_topic("A1")), Topic::Depth("A1".into()));
        assert_eq!(
            Topic::parse(&calibration_topic("A1")),
            Topic::Calibration("A1".into())
        );
        assert_eq!(Topic::parse(FIT_POSES), Topic::FitPoses);
        assert_eq!(Topic::parse(TRUTH_POSES), Topic::TruthPoses);
        assert_eq!(Topic::parse(DIAG_STATS), Topic::DiagStats);
        assert_eq!(Topic::parse(FIT_STATE), Topic::FitState);
        assert_eq!(Topic::parse("/cam/A1/color"), Topic::Other);
        assert_eq!(Topic::parse(FIT_POINTS), Topic::Other);
    }

    #[test]
    fn truth_json_round_trips_and_names_a_wrong_length() {
        let mut t = crate::TruthMessage {
            magic: crate::SCHEMA_MAGIC,
            version: crate::SCHEMA_VERSION,
            object_count: 2,
            frame_slot: 42,
            hand_params: [0.25; 51],
            keypoints: [[0.1, 0.2, 0.3]; 21],
            // Slots past `object_count` are not carried (they read back as identity).
            object_poses: [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]; crate::MAX_TRUTH_OBJECTS],
        };
        t.object_poses[0][4] = 0.5;
        t.object_poses[1][4] = -0.5;
        let text = serde_json::to_string(&TruthJson::from_message(&t)).unwrap();
        assert_eq!(parse_truth(text.as_bytes()).unwrap(), t);
        let mut j = TruthJson::from_message(&t);
        j.hand_params.pop();
        let e = j.to_message().unwrap_err().to_string();
        assert!(e.contains("hand_params: 50 values; expected 51"), "{e}");
        assert!(parse_truth(b"{").is_err());
    }
}
