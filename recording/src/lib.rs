//! dexrig-recording: the JSON messages of a dexrig recording as typed serde structs, defined
//! once for the writer (the daemon) and every reader (`dexrig fit`, `eval`, `export`, the
//! capture replay source), with the JSON Schemas written into the MCAP generated from the
//! structs (schemars), not written by hand.
//!
//! | item | topic | what |
//! |---|---|---|
//! | [`FitPoses`] ([`FitObject`], [`FitHand`], [`FitQuality`]) | `/fit/poses` | the fitted hand and objects of one frame set |
//! | [`HandShapeReport`] ([`ShapeState`]) | in `/fit/poses` and the summary | the subject's hand shape |
//! | [`FitState`] ([`FitStateHand`]) | `/fit/state` | the tracker's state every `logging.snapshot_s`, where `dexrig fit --from-s` starts |
//! | [`TruthPoses`] | `/truth/poses` | ground truth per frame slot (the contract's [`dexrig_contract::recording::TruthJson`]) |
//! | [`RawSet`] | `/raw/sets` | which depth frames make a set in a raw recording |
//! | [`DiagStats`] | `/diag/stats` | the daemon's counters and latencies, once a second |
//! | [`ConfigMetadata`] | metadata `dexrig.config` | the configuration, flags, meshes and depth units a recording was made with |
//! | [`depth`] | `/cam/<serial>/depth` | the one encode/decode pair of a recorded depth frame |
//! | [`poses_schema`], [`state_schema`], [`truth_schema`], [`raw_sets_schema`], [`stats_schema`] | | the generated JSON Schemas |
//! | [`reader`] | every topic | the one reader: the salvaging scanner, topics resolved, damage named |
//! | [`logger`] | every topic | the MCAP logger thread: bounded queue, drop counters, flush, rotation |
//! | [`foxglove_msgs`] | `/tf`, `/cam/<serial>/calibration`, `/fit/points`, `/fit/scene` | builders of the Foxglove messages a recording holds |
//!
//! Topic and schema names stay in [`dexrig_contract::recording`], which every process reads
//! without this crate.
//!
//! Units: metres and poses `T_world_object` as `[qx, qy, qz, qw, tx, ty, tz]`, except where a
//! field's name says `_mm` or `_ms`; times in ns since the Unix epoch (`_unix_ns`).

use std::sync::OnceLock;

pub mod config_meta;
pub mod depth;
pub mod foxglove_msgs;
pub mod logger;
pub mod reader;

pub use config_meta::ConfigMetadata;
pub use dexrig_contract::recording::{RawSetJson as RawSet, TruthJson as TruthPoses};

/// Where the subject's shape estimate stands (lower-case names in JSON).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ShapeState {
    /// `estimate_shape = false`: the model's own shape (with the configured betas).
    #[default]
    Fixed,
    /// Collecting tracked sets, or solving.
    Estimating,
    /// Frozen at the estimate.
    Estimated,
    /// No estimate lowered the energy: the model's own shape is kept.
    Kept,
    /// Loaded from `[hand] shape_file`.
    Loaded,
}

/// The subject's hand shape in the summary and in `/fit/poses`.
#[derive(
    Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
pub struct HandShapeReport {
    /// Where the estimate stands.
    pub state: ShapeState,
    /// The shape in use.
    pub shape: dexrig_fit::hand::HandShape,
    /// Sets the estimate used (0 until there is one).
    pub sets: usize,
    /// Mean joint energy over those sets at the model's own shape and at the estimate (m²).
    pub energy_before: f64,
    /// See `energy_before`.
    pub energy_after: f64,
    /// The last estimate refused because these parameters sat at their bounds (`scale`,
    /// `palm`, `girth`, `thumb` … `pinky`); empty when none was.
    #[serde(default)]
    pub refused_at_bounds: Vec<String>,
}

/// One object of a [`FitPoses`], in configuration order.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct FitObject {
    /// The object's name (the configuration's).
    pub name: String,
    /// `T_world_object` `[qx, qy, qz, qw, tx, ty, tz]` (m); `null` before it was found (or
    /// while it is parked, undetected).
    pub pose_xyzw_t: Option<Vec<f64>>,
    /// How well it fitted.
    #[serde(flatten)]
    pub fit: FitQuality,
}

/// How well a model of a [`FitPoses`] fitted its points in the set (in the JSON, beside the
/// model's other fields).
#[derive(
    Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
pub struct FitQuality {
    /// Points that fitted it in this set.
    #[serde(default)]
    pub inliers: usize,
    /// Their RMS distance to the surface (mm).
    #[serde(default)]
    pub rms_mm: f64,
    /// Declared lost in this set.
    #[serde(default)]
    pub lost: bool,
    /// The tracker's confidence (0–1).
    #[serde(default)]
    pub confidence: f64,
}

/// The fitted hand of a [`FitPoses`], while the joint tracker holds one.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct FitHand {
    /// The 51 pose parameters (the tracker's hand model).
    pub params: Vec<f64>,
    /// The 21 keypoints (m, world), in MANO's order.
    pub keypoints: Vec<[f64; 3]>,
    /// How well it fitted.
    #[serde(flatten)]
    pub fit: FitQuality,
}

/// `/fit/poses`: one frame set's fit, as the daemon published it. Readers of older recordings
/// find the later fields at their defaults.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[schemars(title = "dexrig.FitPoses")]
pub struct FitPoses {
    /// The set's number (the daemon's, from 0).
    pub sequence: u64,
    /// The frame slot (the source's frame index).
    pub frame_slot: u64,
    /// Capture time (ns since the Unix epoch).
    pub capture_unix_ns: u64,
    /// Serials whose depth the set has.
    #[serde(default)]
    pub cameras_present: Vec<String>,
    /// Serials the set lacks.
    #[serde(default)]
    pub cameras_missing: Vec<String>,
    /// The objects, in configuration order.
    #[serde(default)]
    pub objects: Vec<FitObject>,
    /// The hand; `null` while none is tracked.
    #[serde(default)]
    pub hand: Option<FitHand>,
    /// `searching`, `tracking` or `lost`.
    #[serde(default)]
    pub hand_state: String,
    /// The subject's hand shape.
    #[serde(default)]
    pub hand_shape: HandShapeReport,
    /// The joint solve's time (ms).
    #[serde(default)]
    pub fit_ms: f64,
    /// Points fitted.
    #[serde(default)]
    pub points: usize,
    /// The control loop's point budget for the set (absent in older recordings).
    #[serde(default)]
    pub budget_points: Option<usize>,
    /// The control loop's pass budget for the set (absent in older recordings).
    #[serde(default)]
    pub max_passes: Option<usize>,
    /// LM passes run.
    #[serde(default)]
    pub passes: usize,
    /// The hand worker's result taken on this set (`find`, `check`, …): `null` when none
    /// was; absent (`None` here) in recordings of older daemons, which [`Self::worker_taken`]
    /// tells apart.
    #[serde(
        default,
        deserialize_with = "present_or_null",
        skip_serializing_if = "Option::is_none"
    )]
    #[schemars(with = "Option<String>")]
    pub worker_taken: Option<Option<String>>,
    /// Whether the detector's result was taken on this set; `null` without a detector.
    #[serde(default)]
    pub detect_taken: Option<bool>,
}

impl FitPoses {
    /// A raw recording's set (`/raw/sets`) as the poses of a set not fitted yet: its numbers
    /// and cameras, no object, no hand, no budget or worker decision recorded.
    pub fn from_raw_set(r: RawSet) -> Self {
        Self {
            sequence: r.sequence,
            frame_slot: r.frame_slot,
            capture_unix_ns: r.capture_unix_ns,
            cameras_present: r.cameras_present,
            cameras_missing: r.cameras_missing,
            objects: Vec::new(),
            hand: None,
            hand_state: String::new(),
            hand_shape: HandShapeReport::default(),
            fit_ms: 0.0,
            points: 0,
            budget_points: None,
            max_passes: None,
            passes: 0,
            worker_taken: None,
            detect_taken: None,
        }
    }
}

/// `/fit/state`: the tracker's state every `logging.snapshot_s`, enough to start fitting
/// again from that set (`dexrig fit --from-s`: poses and shape; loss counters and the hand
/// worker's work in flight start afresh).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[schemars(title = "dexrig.FitState")]
pub struct FitState {
    /// The set it was taken after.
    pub sequence: u64,
    /// That set's capture time (ns since the Unix epoch).
    pub capture_unix_ns: u64,
    /// Per object (config order): `[qx, qy, qz, qw, tx, ty, tz]` (m, world), `null` unposed.
    pub objects: Vec<Option<[f64; 7]>>,
    /// The hand, when tracked or about to be.
    pub hand: Option<FitStateHand>,
    /// The subject's shape and where its estimate stands.
    pub hand_shape: HandShapeReport,
}

/// The hand in a [`FitState`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct FitStateHand {
    /// Its 51 pose parameters.
    pub params: Vec<f64>,
    /// Tracked (else found and waiting for the objects).
    pub tracked: bool,
}

/// `Some(None)` for an explicit `null`, `None` (via `default`) for an absent key.
fn present_or_null<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<Option<String>>, D::Error> {
    use serde::Deserialize;
    Option::<String>::deserialize(d).map(Some)
}

/// `/diag/stats`: the daemon's counters and latencies, once a second. Counters are totals
/// since the daemon started; a reader of a partial message gets 0 for what it lacks.
#[derive(
    Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(default)]
pub struct DiagStats {
    /// Frame sets fitted per second over the last second.
    pub sets_per_s: f64,
    /// Frames received (valid).
    pub frames: u64,
    /// Frames refused (bad header or size), counted per camera in the summary.
    pub frames_bad: u64,
    /// Frames older than the set being assembled.
    pub frames_stale: u64,
    /// Frame sets assembled.
    pub framesets: u64,
    /// Sets closed at their deadline with a camera missing.
    pub framesets_partial: u64,
    /// Sets dropped because the tracker was busy.
    pub framesets_dropped: u64,
    /// Sets fitted.
    pub framesets_fitted: u64,
    /// Frames the cameras' counters say were never received.
    pub frames_missed: u64,
    /// Stalls: a second without a set.
    pub stalls: u64,
    /// Longest gap between two sets (ms).
    pub set_gap_max_ms: f64,
    /// Fused points of the last set.
    pub points_last: f64,
    /// The control loop's point budget now.
    pub budget_points: usize,
    /// The control loop's LM pass cap now.
    pub budget_passes: usize,
    /// Sets fitted below the configured point budget.
    pub budget_adapted_sets: u64,
    /// Serials of the cameras that delivered in the last second.
    pub cameras_present: Vec<String>,
    /// Serials of the configured cameras that did not.
    pub cameras_absent: Vec<String>,
    /// Capture → poses published, median over the last second (ms; `None` before a set).
    pub latency_p50_ms: Option<f64>,
    /// Recording messages dropped because the logger's queue was full.
    pub log_dropped_queue: u64,
    /// Recording write errors.
    pub log_errors: u64,
}

fn schema_text<T: schemars::JsonSchema>() -> String {
    serde_json::to_string(&schemars::schema_for!(T)).unwrap_or_default()
}

/// The JSON Schema of `/fit/poses`, generated from [`FitPoses`].
pub fn poses_schema() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(schema_text::<FitPoses>)
}

/// The JSON Schema of `/fit/state`, generated from [`FitState`].
pub fn state_schema() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(schema_text::<FitState>)
}

/// The JSON Schema of `/truth/poses`, generated from [`TruthPoses`].
pub fn truth_schema() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(schema_text::<TruthPoses>)
}

/// The JSON Schema of `/diag/stats`, generated from [`DiagStats`].
pub fn stats_schema() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(schema_text::<DiagStats>)
}

/// The JSON Schema of `/raw/sets`, generated from [`RawSet`].
pub fn raw_sets_schema() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(schema_text::<RawSet>)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_are_json_with_their_titles_and_fields() {
        for (text, title, field) in [
            (poses_schema(), "dexrig.FitPoses", "pose_xyzw_t"),
            (truth_schema(), "dexrig.TruthPoses", "hand_params"),
            (raw_sets_schema(), "dexrig.RawSet", "cameras_missing"),
            (state_schema(), "dexrig.FitState", "tracked"),
        ] {
            let v: serde_json::Value = serde_json::from_str(text).unwrap_or_default();
            assert_eq!(v["title"], title, "{text}");
            assert!(text.contains(field), "{title}: no {field}: {text}");
        }
    }

    #[test]
    fn worker_taken_tells_absent_from_null() {
        let base = r#"{"sequence":1,"frame_slot":2,"capture_unix_ns":3,"objects":[]"#;
        let absent: FitPoses = serde_json::from_str(&format!("{base}}}")).unwrap_or_else(|e| {
            panic!("{e}");
        });
        assert_eq!(absent.worker_taken, None);
        let null: FitPoses = serde_json::from_str(&format!("{base},\"worker_taken\":null}}"))
            .unwrap_or_else(|e| {
                panic!("{e}");
            });
        assert_eq!(null.worker_taken, Some(None));
        let text = serde_json::to_string(&null).unwrap_or_default();
        assert!(text.contains("\"worker_taken\":null"), "{text}");
        let back: FitPoses = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back, null);
    }
}
