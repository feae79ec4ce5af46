//! dexrig-ipc-schema: the contract between dexrig processes over iceoryx2 shared memory.
//!
//! | item | what |
//! |---|---|
//! | [`FrameHeader`] | `#[repr(C)]` header in front of each `[u16]` depth payload |
//! | [`check_frame`] | validates a received header against its payload before anyone reads it |
//! | [`ServiceNames`] | `dexrig/cam/<serial>/depth` (+ event service) and `dexrig/sim/truth`, under an optional rig prefix |
//! | [`LIMITS`] | the one set of service limits every process creates services with |
//! | [`TruthMessage`] | simulated ground truth per frame slot |
//! | [`PoseMessage`] | the daemon's fitted hand and object poses per frame set (`dexrig/fit/poses`) |
//! | [`lifecycle`] | `--parent-pid`: a rig process stops once its launcher is gone |
//! | [`clock`] | the frame headers' timebase (CLOCK_MONOTONIC, ns) and the injectable [`clock::Clock`] (system or mock) |
//! | [`recording`] | the MCAP recording's topics, schema names and JSON schemas (writer and readers) |
//! | [`stats`] | the one percentile definition (nearest rank) and [`stats::Quantiles`], for every report |
//! | [`open_depth_service`] / [`open_depth_event`] / [`open_truth_service`] / [`open_pose_service`] | open-or-create with [`LIMITS`] |
//! | [`create_node`] | every process's iceoryx2 node, with the config of [`iceoryx2_config`] (`$DEXRIG_ICEORYX2_CONFIG`, else `/etc/dexrig/iceoryx2.toml`, else built in) |
//!
//! Whoever creates a service first fixes its limits, and iceoryx2's default allows only two
//! publishers, so every process goes through the helpers here.

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::prelude::*;

pub mod clock;
pub mod lifecycle;
pub mod recording;
pub mod stats;

/// `b"DXRG"` as a little-endian u32: the first field of every header.
pub const SCHEMA_MAGIC: u32 = u32::from_le_bytes(*b"DXRG");
/// Bumped on any layout or meaning change of [`FrameHeader`].
pub const SCHEMA_VERSION: u16 = 2;
/// `pixel_format` value: 16-bit depth, little endian (V4L2 'Z16 ').
pub const PIXEL_FORMAT_Z16: u16 = 1;
/// Camera serials are stored NUL-padded in this many bytes.
pub const SERIAL_LEN: usize = 32;
/// Largest frame: 1280 × 720 (D4xx), in pixels.
pub const MAX_PIXELS: usize = 1280 * 720;

/// Frame flags.
pub mod flags {
    /// Produced by the simulator.
    pub const SIMULATED: u32 = 1;
    /// Replayed from a recording.
    pub const REPLAYED: u32 = 1 << 1;
    /// One or more frames were skipped before this one (late, dropped or lost).
    pub const GAP_BEFORE: u32 = 1 << 2;
}

/// The header in front of each depth frame (`[u16]`, row-major, `stride_px` per row).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("DexrigFrameHeader")]
pub struct FrameHeader {
    /// [`SCHEMA_MAGIC`].
    pub magic: u32,
    /// [`SCHEMA_VERSION`].
    pub version: u16,
    /// [`PIXEL_FORMAT_Z16`].
    pub pixel_format: u16,
    /// Camera serial, NUL-padded UTF-8.
    pub serial: [u8; SERIAL_LEN],
    /// Index of the camera in its rig.
    pub camera_index: u32,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Row stride (px, ≥ width).
    pub stride_px: u32,
    /// Publisher's sequence number: +1 per published frame.
    pub sequence: u64,
    /// The device's frame counter (or the source's frame slot for simulated sources).
    pub device_frame_counter: u64,
    /// Device timestamp (ns, device clock).
    pub device_timestamp_ns: u64,
    /// Host capture time, CLOCK_MONOTONIC (ns).
    pub host_monotonic_ns: u64,
    /// CLOCK_REALTIME − CLOCK_MONOTONIC at capture (ns), to map to wall time.
    pub realtime_offset_ns: i64,
    /// Metres per depth unit (0.001 for millimetres).
    pub depth_unit_m: f32,
    /// [`flags`] bits.
    pub flags: u32,
}

// Layout assertions: the header is shared between processes built separately.
const _: () = assert!(core::mem::size_of::<FrameHeader>() == 104);
const _: () = assert!(core::mem::align_of::<FrameHeader>() == 8);
const _: () = assert!(core::mem::offset_of!(FrameHeader, version) == 4);
const _: () = assert!(core::mem::offset_of!(FrameHeader, serial) == 8);
const _: () = assert!(core::mem::offset_of!(FrameHeader, sequence) == 56);
const _: () = assert!(core::mem::offset_of!(FrameHeader, depth_unit_m) == 96);
const _: () = assert!(core::mem::offset_of!(FrameHeader, flags) == 100);

impl FrameHeader {
    /// A header for `serial` with the current magic and version; the rest zeroed.
    pub fn new(serial: &str, camera_index: u32, width: u32, height: u32) -> Self {
        let mut s = [0u8; SERIAL_LEN];
        for (d, b) in s.iter_mut().zip(serial.as_bytes()) {
            *d = *b;
        }
        Self {
            magic: SCHEMA_MAGIC,
            version: SCHEMA_VERSION,
            pixel_format: PIXEL_FORMAT_Z16,
            serial: s,
            camera_index,
            width,
            height,
            stride_px: width,
            sequence: 0,
            device_frame_counter: 0,
            device_timestamp_ns: 0,
            host_monotonic_ns: 0,
            realtime_offset_ns: 0,
            depth_unit_m: 0.001,
            flags: 0,
        }
    }

    /// The serial as a string (up to the first NUL; invalid UTF-8 replaced).
    pub fn serial_str(&self) -> String {
        let end = self
            .serial
            .iter()
            .position(|b| *b == 0)
            .unwrap_or(SERIAL_LEN);
        String::from_utf8_lossy(&self.serial[..end]).into_owned()
    }
}

/// Why a received frame must not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// Not a dexrig header.
    #[error("frame magic {found:#010x} is not dexrig's {expected:#010x}")]
    Magic {
        /// Found.
        found: u32,
        /// Expected.
        expected: u32,
    },
    /// A peer built with another schema version.
    #[error("camera {serial}: peer speaks frame schema version {peer}, this process speaks version {ours}; frame not read")]
    Version {
        /// Camera.
        serial: String,
        /// The peer's version.
        peer: u16,
        /// Ours.
        ours: u16,
    },
    /// Unsupported pixel format.
    #[error("camera {serial}: pixel format {format} is not Z16")]
    Format {
        /// Camera.
        serial: String,
        /// Found.
        format: u16,
    },
    /// Header and payload disagree.
    #[error("camera {serial}: header says {width}x{height} (stride {stride}) but the payload holds {len} pixels")]
    Size {
        /// Camera.
        serial: String,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Stride.
        stride: u32,
        /// Payload pixels.
        len: usize,
    },
}

/// Checks a received header against its payload length (pixels). Call before reading.
///
/// # Errors
/// Wrong magic, another schema version, a format other than Z16, or a size mismatch.
pub fn check_frame(h: &FrameHeader, payload_len: usize) -> Result<(), FrameError> {
    if h.magic != SCHEMA_MAGIC {
        return Err(FrameError::Magic {
            found: h.magic,
            expected: SCHEMA_MAGIC,
        });
    }
    if h.version != SCHEMA_VERSION {
        return Err(FrameError::Version {
            serial: h.serial_str(),
            peer: h.version,
            ours: SCHEMA_VERSION,
        });
    }
    if h.pixel_format != PIXEL_FORMAT_Z16 {
        return Err(FrameError::Format {
            serial: h.serial_str(),
            format: h.pixel_format,
        });
    }
    let need = (h.stride_px as usize).checked_mul(h.height as usize);
    if h.width == 0
        || h.stride_px < h.width
        || need != Some(payload_len)
        || payload_len > MAX_PIXELS
    {
        return Err(FrameError::Size {
            serial: h.serial_str(),
            width: h.width,
            height: h.height,
            stride: h.stride_px,
            len: payload_len,
        });
    }
    Ok(())
}

/// Most objects a [`TruthMessage`] carries.
pub const MAX_TRUTH_OBJECTS: usize = 4;

/// Ground truth of a simulated frame, on `[<rig>/]dexrig/sim/truth` (world frame, metres).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("DexrigTruthMessage")]
pub struct TruthMessage {
    /// [`SCHEMA_MAGIC`].
    pub magic: u32,
    /// [`SCHEMA_VERSION`].
    pub version: u16,
    /// Objects used in `object_poses`.
    pub object_count: u16,
    /// The frame slot this truth belongs to (matches `FrameHeader::device_frame_counter`).
    pub frame_slot: u64,
    /// Hand pose: 51 parameters (global axis-angle, 45 joint axis-angles, translation m).
    pub hand_params: [f64; 51],
    /// The 21 hand keypoints in DexYCB order (m, world).
    pub keypoints: [[f64; 3]; 21],
    /// Object poses `T_world_object` as quaternion x, y, z, w then translation (m), as
    /// DexYCB's `pose_y`.
    pub object_poses: [[f64; 7]; MAX_TRUTH_OBJECTS],
}

const _: () =
    assert!(core::mem::size_of::<TruthMessage>() == 16 + 51 * 8 + 21 * 24 + MAX_TRUTH_OBJECTS * 56);

/// The truth publish-subscribe service type.
pub type TruthService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, TruthMessage, ()>;

/// Opens (or creates, with [`LIMITS`]) the truth service `name`.
///
/// # Errors
/// An invalid name, or an existing service with other limits or types.
pub fn open_truth_service(node: &Node<ipc::Service>, name: &str) -> Result<TruthService, IpcError> {
    let sn: ServiceName = name
        .try_into()
        .map_err(iox(format!("service name '{name}'")))?;
    with_limits(
        node.service_builder(&sn)
            .publish_subscribe::<TruthMessage>(),
    )
    .open_or_create()
    .map_err(iox(format!("open truth service '{name}'")))
}

/// Most objects a [`PoseMessage`] carries.
pub const MAX_POSE_OBJECTS: usize = 8;

/// Fit quality of one model in a [`PoseMessage`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("DexrigFitQuality")]
pub struct FitQuality {
    /// Fused points associated with this model this frame.
    pub inliers: u32,
    /// 1 when the tracker declared the model lost this frame (its pose is the last good one).
    pub lost: u32,
    /// RMS point-to-surface residual of the associated points (m).
    pub rms_m: f64,
    /// 0–1: the fit's evidence against the model's own typical inlier count, times its fit
    /// against its own typical RMS (low: largely missing depth, or a doubtful fit).
    pub confidence: f64,
}

/// The daemon's fitted poses for one frame set, on `[<rig>/]dexrig/fit/poses` (world frame,
/// metres, nanoseconds).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("DexrigPoseMessage")]
pub struct PoseMessage {
    /// [`SCHEMA_MAGIC`].
    pub magic: u32,
    /// [`SCHEMA_VERSION`].
    pub version: u16,
    /// Objects used in `object_poses`/`object_quality`.
    pub object_count: u16,
    /// The daemon's frame-set sequence number.
    pub sequence: u64,
    /// Frame slot of the set (the cameras' `device_frame_counter`).
    pub frame_slot: u64,
    /// Capture time of the set: the earliest camera's `host_monotonic_ns` (CLOCK_MONOTONIC ns).
    pub capture_monotonic_ns: u64,
    /// CLOCK_MONOTONIC ns when this message was published.
    pub publish_monotonic_ns: u64,
    /// Bit i set: camera i of the daemon's configuration contributed to this set.
    pub cameras_present: u64,
    /// Object poses `T_world_object`: quaternion x, y, z, w then translation (m).
    pub object_poses: [[f64; 7]; MAX_POSE_OBJECTS],
    /// Per object fit quality.
    pub object_quality: [FitQuality; MAX_POSE_OBJECTS],
    /// Hand pose: 51 parameters (global axis-angle, 45 joint axis-angles, translation m).
    pub hand_params: [f64; 51],
    /// The 21 hand keypoints in DexYCB order (m, world).
    pub keypoints: [[f64; 3]; 21],
    /// Hand fit quality.
    pub hand_quality: FitQuality,
    /// The hand's state: [`HAND_SEARCHING`], [`HAND_TRACKING`] or [`HAND_LOST`].
    pub hand_state: u32,
    /// Zero.
    pub reserved: u32,
}

impl Default for PoseMessage {
    /// A set's message before any fit: this schema, identity object poses, the hand
    /// searching (lost, zero parameters).
    fn default() -> Self {
        Self {
            magic: SCHEMA_MAGIC,
            version: SCHEMA_VERSION,
            object_count: 0,
            sequence: 0,
            frame_slot: 0,
            capture_monotonic_ns: 0,
            publish_monotonic_ns: 0,
            cameras_present: 0,
            object_poses: [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]; MAX_POSE_OBJECTS],
            object_quality: [FitQuality::default(); MAX_POSE_OBJECTS],
            hand_params: [0.0; 51],
            keypoints: [[0.0; 3]; 21],
            hand_quality: FitQuality {
                lost: 1,
                ..FitQuality::default()
            },
            hand_state: HAND_SEARCHING,
            reserved: 0,
        }
    }
}

/// `PoseMessage::hand_state`: no hand pose yet; the daemon is looking for the hand (its
/// parameters and keypoints are zero).
pub const HAND_SEARCHING: u32 = 0;
/// `PoseMessage::hand_state`: the hand is tracked.
pub const HAND_TRACKING: u32 = 1;
/// `PoseMessage::hand_state`: the tracked hand failed its loss test this set (its pose is the
/// fit's; after `reinit_after` such sets it is searched for again).
pub const HAND_LOST: u32 = 2;

/// The name of a `hand_state` value: `searching`, `tracking` or `lost`.
pub fn hand_state_name(state: u32) -> &'static str {
    match state {
        HAND_TRACKING => "tracking",
        HAND_LOST => "lost",
        _ => "searching",
    }
}

const _: () = assert!(
    core::mem::size_of::<PoseMessage>()
        == 8 + 5 * 8 + MAX_POSE_OBJECTS * (56 + 24) + 51 * 8 + 21 * 24 + 24 + 8
);

/// The pose publish-subscribe service type.
pub type PoseService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, PoseMessage, ()>;

/// Opens (or creates, with [`LIMITS`]) the pose service `name`.
///
/// # Errors
/// An invalid name, or an existing service with other limits or types.
pub fn open_pose_service(node: &Node<ipc::Service>, name: &str) -> Result<PoseService, IpcError> {
    let sn: ServiceName = name
        .try_into()
        .map_err(iox(format!("service name '{name}'")))?;
    with_limits(node.service_builder(&sn).publish_subscribe::<PoseMessage>())
        .open_or_create()
        .map_err(iox(format!("open pose service '{name}'")))
}

/// Service limits shared by every dexrig process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceLimits {
    /// Publishers per camera service: the capture process, plus one for a restarted process
    /// while the dead one is being cleaned up.
    pub max_publishers: usize,
    /// Subscribers: the daemon, a recorder, a viewer, and one spare (tests, tools).
    pub max_subscribers: usize,
    /// Samples a subscriber queues; the oldest is dropped when full (the publisher never
    /// blocks).
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber may hold at once, per publisher.
    pub subscriber_max_borrowed_samples: usize,
    /// Nodes that may open a service.
    pub max_nodes: usize,
    /// Static allocation per publisher: the largest frame (pixels).
    pub max_slice_len: usize,
}

/// The one set of limits (see the crate docs).
pub const LIMITS: ServiceLimits = ServiceLimits {
    max_publishers: 2,
    max_subscribers: 4,
    subscriber_max_buffer_size: 4,
    subscriber_max_borrowed_samples: 2,
    max_nodes: 8,
    max_slice_len: MAX_PIXELS,
};

/// Service names under an optional rig prefix (so two rigs, or two tests, can share a host).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

impl ServiceNames {
    /// Names under `rig` (empty: no prefix, the rig default).
    pub fn new(rig: &str) -> Self {
        let prefix = if rig.is_empty() {
            String::new()
        } else {
            format!("{}/", rig.trim_matches('/'))
        };
        Self { prefix }
    }

    /// `[<rig>/]dexrig/cam/<serial>/depth` (the data service, and its event service).
    pub fn depth(&self, serial: &str) -> String {
        format!("{}dexrig/cam/{serial}/depth", self.prefix)
    }

    /// `[<rig>/]dexrig/sim/truth`.
    pub fn truth(&self) -> String {
        format!("{}dexrig/sim/truth", self.prefix)
    }

    /// `[<rig>/]dexrig/fit/poses`, the daemon's output.
    pub fn poses(&self) -> String {
        format!("{}dexrig/fit/poses", self.prefix)
    }
}

/// The depth publish-subscribe service type.
pub type DepthService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [u16],
    FrameHeader,
>;
/// The wake-up event service type.
pub type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Errors of iceoryx2 calls: what was being done (naming the service, port or camera), with
/// iceoryx2's own error kept as the typed source.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// An iceoryx2 failure.
    #[error("{what}: {source}")]
    Iceoryx {
        /// What failed (names the service).
        what: String,
        /// iceoryx2's error (e.g. `PublisherCreateError`, `NodeCreationFailure`).
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// The iceoryx2 config file could not be read or is not a valid iceoryx2 config.
    #[error("iceoryx2 config {path} ({origin}): {message}")]
    Config {
        /// The config file.
        path: String,
        /// How the file was chosen (`$DEXRIG_ICEORYX2_CONFIG` or the installed default).
        origin: String,
        /// What is wrong (names the key for an unknown key).
        message: String,
    },
    /// iceoryx2 could not create this process's node.
    #[error("{what}: {source} ({context})")]
    Node {
        /// What the node was for.
        what: String,
        /// iceoryx2's error.
        source: NodeCreationFailure,
        /// The config's origin ([`ConfigOrigin`]) and `global.root-path`, then, when the
        /// root folder (or `/dev/shm`) is unusable to this process, what is wrong and how to
        /// fix it.
        context: String,
    },
}

impl IpcError {
    /// Wraps iceoryx2's error `source` with what was being done.
    pub fn iceoryx<E: std::error::Error + Send + Sync + 'static>(
        what: impl Into<String>,
        source: E,
    ) -> Self {
        Self::Iceoryx {
            what: what.into(),
            source: Box::new(source),
        }
    }
}

/// `map_err` adapter: [`IpcError::iceoryx`] with `what`.
pub fn iox<E: std::error::Error + Send + Sync + 'static>(
    what: impl Into<String>,
) -> impl FnOnce(E) -> IpcError {
    let what = what.into();
    move |e| IpcError::iceoryx(what, e)
}

/// Environment variable naming the iceoryx2 config file every dexrig process loads.
pub const ICEORYX2_CONFIG_ENV: &str = "DEXRIG_ICEORYX2_CONFIG";
/// The installed iceoryx2 config (`systemd/install.sh`), read when [`ICEORYX2_CONFIG_ENV`] is
/// unset and the file exists.
pub const ICEORYX2_CONFIG_PATH: &str = "/etc/dexrig/iceoryx2.toml";

/// Where a process's iceoryx2 config came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConfigOrigin {
    /// The file named by [`ICEORYX2_CONFIG_ENV`].
    Env(std::path::PathBuf),
    /// [`ICEORYX2_CONFIG_PATH`] (or the path given to [`iceoryx2_config_from`]).
    Installed(std::path::PathBuf),
    /// No file: [`builtin_iceoryx2_config`].
    BuiltIn,
}

impl std::fmt::Display for ConfigOrigin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Env(p) => write!(f, "{} (from ${ICEORYX2_CONFIG_ENV})", p.display()),
            Self::Installed(p) => write!(f, "{}", p.display()),
            Self::BuiltIn => write!(
                f,
                "built in (${ICEORYX2_CONFIG_ENV} unset, no {ICEORYX2_CONFIG_PATH})"
            ),
        }
    }
}

/// dexrig's iceoryx2 config when no file is given: iceoryx2's own defaults (root
/// `/tmp/iceoryx2/`, prefix `iox2_`, dead nodes cleaned up when a node is created), so
/// processes with and without `systemd/iceoryx2.toml` (which repeats them) and iceoryx2's own
/// tools (`iox2`) share one instance. Service limits do not come from here: every service is
/// created with [`LIMITS`].
pub fn builtin_iceoryx2_config() -> Config {
    Config::default()
}

/// Keys an iceoryx2 0.10 config may hold that are absent from a serialised default config
/// (options that default to none); anything under them is accepted.
const OPTIONAL_CONFIG_KEYS: &[&str] = &[
    "global.service.flatbuffer-schema-path",
    "defaults.event.deadline",
    "defaults.event.notifier-created-event",
    "defaults.event.notifier-dropped-event",
    "defaults.event.notifier-dead-event",
];

/// The first key of `file` (dotted path) that `known` (the default config as TOML) lacks.
fn unknown_key(file: &toml::Table, known: &toml::Table, prefix: &str) -> Option<String> {
    for (k, v) in file {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        if OPTIONAL_CONFIG_KEYS.contains(&path.as_str()) {
            continue;
        }
        match (v, known.get(k)) {
            (_, None) => return Some(path),
            (toml::Value::Table(t), Some(toml::Value::Table(kt))) => {
                if let Some(u) = unknown_key(t, kt, &path) {
                    return Some(u);
                }
            }
            _ => {}
        }
    }
    None
}

/// Parses an iceoryx2 config file's text. Every key must be one iceoryx2 0.10 knows (a typo
/// is an error naming the key, not a silently ignored setting); absent keys keep iceoryx2's
/// defaults.
///
/// # Errors
/// A TOML syntax error, a wrong type, or an unknown key (as text).
pub fn parse_iceoryx2_config(text: &str) -> Result<Config, String> {
    let table: toml::Table = toml::from_str(text).map_err(|e| e.to_string().trim().to_owned())?;
    let known: toml::Table = toml::Table::try_from(Config::default()).map_err(|e| e.to_string())?;
    if let Some(k) = unknown_key(&table, &known, "") {
        return Err(format!("unknown key '{k}' (not an iceoryx2 0.10 setting)"));
    }
    toml::from_str(text).map_err(|e| e.to_string().trim().to_owned())
}

/// [`iceoryx2_config`] with the variable's value and the installed path given (for tests).
///
/// # Errors
/// As [`iceoryx2_config`].
pub fn iceoryx2_config_from(
    env: Option<std::ffi::OsString>,
    installed: &std::path::Path,
) -> Result<(Config, ConfigOrigin), IpcError> {
    let origin = match env.filter(|v| !v.is_empty()) {
        Some(v) => ConfigOrigin::Env(v.into()),
        None => match std::fs::symlink_metadata(installed) {
            Ok(_) => ConfigOrigin::Installed(installed.to_owned()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok((builtin_iceoryx2_config(), ConfigOrigin::BuiltIn))
            }
            Err(e) => {
                return Err(IpcError::Config {
                    path: installed.display().to_string(),
                    origin: "installed default".into(),
                    message: e.to_string(),
                })
            }
        },
    };
    let (path, how) = match &origin {
        ConfigOrigin::Env(p) => (p.clone(), format!("${ICEORYX2_CONFIG_ENV}")),
        ConfigOrigin::Installed(p) => (p.clone(), "installed default".to_owned()),
        ConfigOrigin::BuiltIn => return Ok((builtin_iceoryx2_config(), origin)),
    };
    let err = |message: String| IpcError::Config {
        path: path.display().to_string(),
        origin: how.clone(),
        message,
    };
    let text = std::fs::read_to_string(&path).map_err(|e| err(e.to_string()))?;
    let cfg = parse_iceoryx2_config(&text).map_err(err)?;
    Ok((cfg, origin))
}

/// The iceoryx2 config of this process: the file named by `$DEXRIG_ICEORYX2_CONFIG` if set,
/// else `/etc/dexrig/iceoryx2.toml` if it exists, else [`builtin_iceoryx2_config`]. Nothing is
/// printed (iceoryx2's "No config file was loaded" warning comes only from its global config,
/// which [`create_node`] does not fall back on).
///
/// # Errors
/// The chosen file cannot be read or is not a valid config (the error names the file, and the
/// key when one is unknown).
pub fn iceoryx2_config() -> Result<(Config, ConfigOrigin), IpcError> {
    iceoryx2_config_from(
        std::env::var_os(ICEORYX2_CONFIG_ENV),
        std::path::Path::new(ICEORYX2_CONFIG_PATH),
    )
}

/// Creates this process's iceoryx2 node with [`iceoryx2_config`] and `signal_handling`
/// (dexrig's processes use [`SignalHandlingMode::Disabled`] and handle SIGTERM themselves).
/// Every dexrig process creates its nodes here, so all of them join the same iceoryx2
/// instance (root folder and prefix). `what` says what the node is for, in errors.
///
/// # Errors
/// The config cannot be loaded, or iceoryx2 fails to create the node: then the error names
/// the config, its root folder and, when the root folder (or `/dev/shm`) is unusable to this
/// process (another user's `/tmp/iceoryx2`, say), who owns it and how to fix it.
pub fn create_node(
    what: &str,
    signal_handling: SignalHandlingMode,
) -> Result<Node<ipc::Service>, IpcError> {
    let (cfg, origin) = iceoryx2_config()?;
    // Also iceoryx2's global config (what it falls back on when it cleans up after a dead
    // node whose own config is unreadable), so that it never loads defaults behind our back.
    match &origin {
        ConfigOrigin::Env(p) | ConfigOrigin::Installed(p) => set_global_config_from(p),
        // iceoryx2 0.10 takes a global config only from a file: write the built-in one to a
        // file of this process's own, load it, and remove it again.
        ConfigOrigin::BuiltIn => {
            if let Ok(text) = toml::to_string(&cfg) {
                let p = std::env::temp_dir().join(format!(
                    "dexrig-iceoryx2-builtin-{}.toml",
                    std::process::id()
                ));
                if std::fs::write(&p, text).is_ok() {
                    set_global_config_from(&p);
                }
                let _ = std::fs::remove_file(&p);
            }
        }
    }
    create_node_with(&cfg, &origin, what, signal_handling)
}

/// Sets iceoryx2's global config from `path` once per process (later calls, and a file that
/// cannot be read, leave it as it is: the node itself is always created with the config given).
fn set_global_config_from(path: &std::path::Path) {
    if let Ok(fp) = FilePath::new(path.as_os_str().as_encoded_bytes()) {
        let _ = Config::setup_global_config_from_file(&fp);
    }
}

/// [`create_node`] with the config given.
fn create_node_with(
    cfg: &Config,
    origin: &ConfigOrigin,
    what: &str,
    signal_handling: SignalHandlingMode,
) -> Result<Node<ipc::Service>, IpcError> {
    NodeBuilder::new()
        .config(cfg)
        .signal_handling_mode(signal_handling)
        .create::<ipc::Service>()
        .map_err(|source| {
            let root = cfg.global.root_path().to_string();
            let hint = root_folder_hint(std::path::Path::new(&root), origin)
                .map(|h| format!("; {h}"))
                .unwrap_or_default();
            IpcError::Node {
                what: what.to_owned(),
                source,
                context: format!("iceoryx2 config: {origin}; root {root}{hint}"),
            }
        })
}

/// Why this process cannot use iceoryx2's `root` folder (or `/dev/shm`), and the fix; `None`
/// when nothing visible is wrong.
pub fn root_folder_hint(root: &std::path::Path, origin: &ConfigOrigin) -> Option<String> {
    use rustix::fs::Access;
    use std::os::unix::fs::MetadataExt;
    let uid = rustix::process::geteuid().as_raw();
    let where_set = match origin {
        ConfigOrigin::Env(p) | ConfigOrigin::Installed(p) => p.display().to_string(),
        ConfigOrigin::BuiltIn => format!("{ICEORYX2_CONFIG_PATH} (or ${ICEORYX2_CONFIG_ENV})"),
    };
    let rw = Access::WRITE_OK | Access::EXEC_OK;
    // The root itself, then the folders iceoryx2 keeps in it.
    for dir in [root.to_owned(), root.join("nodes"), root.join("services")] {
        let Ok(md) = std::fs::metadata(&dir) else {
            continue;
        };
        if !md.is_dir() {
            return Some(format!(
                "{} is not a folder: remove it, or set global.root-path in {where_set}",
                dir.display()
            ));
        }
        if rustix::fs::access(&dir, rw).is_err() {
            return Some(format!(
                "{} belongs to uid {} (mode {:04o}) and this process (uid {uid}) cannot create \
                 files in it: another user's iceoryx2 instance holds it; stop that user's \
                 iceoryx2 processes and remove it (`rm -rf {}` as its owner or root), or set \
                 global.root-path in {where_set} to a folder of this user",
                dir.display(),
                md.uid(),
                md.mode() & 0o7777,
                root.display()
            ));
        }
    }
    if std::fs::metadata(root).is_err() {
        // Not there: iceoryx2 creates it, which needs a writable parent.
        if let Some(parent) = root.parent().filter(|p| !p.as_os_str().is_empty()) {
            if rustix::fs::access(parent, rw).is_err() {
                return Some(format!(
                    "{} does not exist and this process (uid {uid}) cannot create it in {} \
                     (read-only, e.g. under systemd's ProtectSystem=strict: create it first, \
                     /etc/tmpfiles.d/dexrig.conf, and list it in ReadWritePaths=)",
                    root.display(),
                    parent.display()
                ));
            }
        }
    }
    let shm = std::path::Path::new("/dev/shm");
    if shm.is_dir() && rustix::fs::access(shm, rw).is_err() {
        return Some(format!(
            "/dev/shm is not writable by this process (uid {uid}): iceoryx2 keeps its segments there"
        ));
    }
    None
}

/// Applies [`LIMITS`] to a publish-subscribe service builder (no history: late joiners get
/// only new frames).
fn with_limits<P, H>(
    b: iceoryx2::service::builder::publish_subscribe::Builder<P, H, ipc::Service>,
) -> iceoryx2::service::builder::publish_subscribe::Builder<P, H, ipc::Service>
where
    P: std::fmt::Debug + IceoryxSend + ?Sized,
    H: std::fmt::Debug + ZeroCopySend,
{
    b.max_publishers(LIMITS.max_publishers)
        .max_subscribers(LIMITS.max_subscribers)
        .subscriber_max_buffer_size(LIMITS.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(LIMITS.subscriber_max_borrowed_samples)
        .max_nodes(LIMITS.max_nodes)
        .history_size(0)
}

/// Opens (or creates, with [`LIMITS`]) the depth service `name`.
///
/// # Errors
/// An invalid name, or an existing service with other limits or types.
pub fn open_depth_service(node: &Node<ipc::Service>, name: &str) -> Result<DepthService, IpcError> {
    let sn: ServiceName = name
        .try_into()
        .map_err(iox(format!("service name '{name}'")))?;
    with_limits(
        node.service_builder(&sn)
            .publish_subscribe::<[u16]>()
            .user_header::<FrameHeader>(),
    )
    .open_or_create()
    .map_err(iox(format!("open depth service '{name}'")))
}

/// Opens (or creates, with [`LIMITS`]) the event service of the same name.
///
/// # Errors
/// An invalid name, or an existing service with other limits.
pub fn open_depth_event(node: &Node<ipc::Service>, name: &str) -> Result<EventService, IpcError> {
    let sn: ServiceName = name
        .try_into()
        .map_err(iox(format!("service name '{name}'")))?;
    node.service_builder(&sn)
        .event()
        .max_notifiers(LIMITS.max_publishers)
        .max_listeners(LIMITS.max_subscribers)
        .max_nodes(LIMITS.max_nodes)
        .open_or_create()
        .map_err(iox(format!("open event service '{name}'")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_checks() {
        let h = FrameHeader::new("836212060125", 3, 4, 2);
        assert_eq!(h.serial_str(), "836212060125");
        assert!(check_frame(&h, 8).is_ok());
        let e = check_frame(&h, 9).unwrap_err();
        assert!(
            e.to_string().contains("836212060125") && e.to_string().contains("9 pixels"),
            "{e}"
        );
        let mut v = h;
        v.version = 7;
        let e = check_frame(&v, 8).unwrap_err();
        assert!(
            e.to_string().contains("version 7")
                && e.to_string().contains(&format!("version {SCHEMA_VERSION}")),
            "{e}"
        );
        let mut m = h;
        m.magic = 0;
        assert!(matches!(check_frame(&m, 8), Err(FrameError::Magic { .. })));
    }

    /// A scratch folder removed on drop.
    struct Scratch(std::path::PathBuf);

    impl Scratch {
        fn new(tag: &str) -> Self {
            let d = std::env::temp_dir().join(format!(
                "dexrig-ipc-{tag}-{}-{:?}",
                std::process::id(),
                std::thread::current().id()
            ));
            let _ = std::fs::remove_dir_all(&d);
            std::fs::create_dir_all(&d).unwrap();
            Self(d)
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn the_shipped_config_is_the_built_in_one() {
        let shipped = parse_iceoryx2_config(include_str!("../../systemd/iceoryx2.toml")).unwrap();
        assert_eq!(shipped, builtin_iceoryx2_config());
        assert_eq!(shipped.global.root_path().to_string(), "/tmp/iceoryx2/");
    }

    #[test]
    fn config_files_are_checked_key_by_key() {
        let c = parse_iceoryx2_config("[global]\nroot-path = \"/run/x/\"\n").unwrap();
        assert_eq!(c.global.root_path().to_string(), "/run/x/");
        assert_eq!(c.global.prefix, builtin_iceoryx2_config().global.prefix);
        let c = parse_iceoryx2_config("[defaults.event]\ndeadline = { secs = 1, nanos = 0 }\n")
            .unwrap();
        assert_eq!(
            c.defaults.event.deadline,
            Some(std::time::Duration::from_secs(1))
        );
        let e = parse_iceoryx2_config("[global.node]\ncleanup-dead-nodes = true\n").unwrap_err();
        assert!(e.contains("'global.node.cleanup-dead-nodes'"), "{e}");
        let e = parse_iceoryx2_config("[global]\nroot_path = \"/x/\"\n").unwrap_err();
        assert!(e.contains("'global.root_path'"), "{e}");
        let e = parse_iceoryx2_config("[global]\nprefix = 3\n").unwrap_err();
        assert!(e.contains("prefix") || e.contains("line 2"), "{e}");
        assert!(parse_iceoryx2_config("[global\n").is_err());
    }

    #[test]
    fn the_config_comes_from_the_variable_then_the_installed_file_then_built_in() {
        let d = Scratch::new("cfg");
        let installed = d.0.join("iceoryx2.toml");
        let (c, o) = iceoryx2_config_from(None, &installed).unwrap();
        assert_eq!((c, o), (builtin_iceoryx2_config(), ConfigOrigin::BuiltIn));
        std::fs::write(&installed, "[global]\nprefix = \"inst_\"\n").unwrap();
        let (c, o) = iceoryx2_config_from(Some("".into()), &installed).unwrap();
        assert_eq!(o, ConfigOrigin::Installed(installed.clone()));
        assert_eq!(c.global.prefix.to_string(), "inst_");
        let env = d.0.join("env.toml");
        std::fs::write(&env, "[global]\nprefix = \"env_\"\n").unwrap();
        let (c, o) = iceoryx2_config_from(Some(env.clone().into()), &installed).unwrap();
        assert_eq!(o, ConfigOrigin::Env(env.clone()));
        assert_eq!(c.global.prefix.to_string(), "env_");
        assert!(o.to_string().contains(ICEORYX2_CONFIG_ENV), "{o}");
        // A variable naming a missing file is an error, not a silent fallback.
        let missing = d.0.join("missing.toml");
        let e = iceoryx2_config_from(Some(missing.clone().into()), &installed)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&missing.display().to_string()) && e.contains(ICEORYX2_CONFIG_ENV),
            "{e}"
        );
        std::fs::write(&installed, "[global]\nrootpath = \"/x/\"\n").unwrap();
        let e = iceoryx2_config_from(None, &installed)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&installed.display().to_string()) && e.contains("global.rootpath"),
            "{e}"
        );
    }

    #[test]
    fn a_root_folder_that_is_a_file_is_named() {
        let d = Scratch::new("rootfile");
        let root = d.0.join("iceoryx2");
        std::fs::write(&root, "").unwrap();
        let h = root_folder_hint(&root, &ConfigOrigin::BuiltIn).unwrap();
        assert!(
            h.contains(&root.display().to_string()) && h.contains("not a folder"),
            "{h}"
        );
        std::fs::remove_file(&root).unwrap();
        std::fs::create_dir(&root).unwrap();
        assert_eq!(root_folder_hint(&root, &ConfigOrigin::BuiltIn), None);
    }

    /// Another user's root folder (mode 0700): node creation fails, and the error names the
    /// folder, its owner and the fix. Needs root (the test thread switches to uid 65534);
    /// skipped with a message otherwise.
    #[test]
    fn another_users_root_folder_is_named_in_the_node_error() {
        if rustix::process::geteuid().as_raw() != 0 {
            eprintln!("skipped: needs root to act as another uid");
            return;
        }
        let d = Scratch::new("otheruid");
        let root = d.0.join("iox2-root");
        std::fs::create_dir(&root).unwrap();
        std::fs::create_dir(root.join("nodes")).unwrap();
        std::fs::set_permissions(&root, std::os::unix::fs::PermissionsExt::from_mode(0o700))
            .unwrap();
        std::fs::set_permissions(&d.0, std::os::unix::fs::PermissionsExt::from_mode(0o755))
            .unwrap();
        let cfg_file = d.0.join("iceoryx2.toml");
        std::fs::write(
            &cfg_file,
            format!(
                "[global]\nroot-path = \"{}/\"\nprefix = \"dxt{}_\"\n",
                root.display(),
                std::process::id()
            ),
        )
        .unwrap();
        std::fs::set_permissions(
            &cfg_file,
            std::os::unix::fs::PermissionsExt::from_mode(0o644),
        )
        .unwrap();
        let (cfg, origin) =
            iceoryx2_config_from(Some(cfg_file.clone().into()), std::path::Path::new("/none"))
                .unwrap();
        let root2 = root.clone();
        // A thread of its own with uid 65534 (rustix changes only the calling thread).
        let e = std::thread::spawn(move || {
            let nobody = rustix::process::Uid::from_raw(65534);
            rustix::thread::set_thread_res_uid(nobody, nobody, nobody)?;
            let hint = root_folder_hint(&root2, &origin);
            let e = create_node_with(&cfg, &origin, "test node", SignalHandlingMode::Disabled)
                .err()
                .map(|e| e.to_string());
            Ok::<_, rustix::io::Errno>((hint, e))
        })
        .join()
        .unwrap();
        let (hint, err) = match e {
            Ok(v) => v,
            Err(e) => {
                eprintln!("skipped: cannot act as uid 65534 here (setresuid: {e})");
                return;
            }
        };
        let hint = hint.unwrap();
        assert!(
            hint.contains(&root.display().to_string())
                && hint.contains("uid 0")
                && hint.contains("mode 0700")
                && hint.contains("uid 65534")
                && hint.contains(&cfg_file.display().to_string()),
            "{hint}"
        );
        let err = err.expect("node creation in another user's folder must fail");
        assert!(
            err.contains("test node")
                && err.contains("mode 0700")
                && err.contains("uid 65534")
                && err.contains("global.root-path"),
            "{err}"
        );
        // What iceoryx2 left in /dev/shm before it failed (this test's own prefix).
        let prefix = format!("dxt{}_", std::process::id());
        for f in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            if f.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(f.path());
            }
        }
    }

    #[test]
    fn names_have_the_rig_prefix() {
        assert_eq!(ServiceNames::new("").depth("A1"), "dexrig/cam/A1/depth");
        assert_eq!(
            ServiceNames::new("rig7").depth("A1"),
            "rig7/dexrig/cam/A1/depth"
        );
        assert_eq!(ServiceNames::new("/rig7/").truth(), "rig7/dexrig/sim/truth");
    }
}
