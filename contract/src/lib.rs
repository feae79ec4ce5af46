//! dexrig-contract: what dexrig processes agree on, without the transport: the frame header in
//! front of each depth payload, the ground truth and pose messages, the service names and
//! limits, the recording's topics, the clock and the one percentile. No iceoryx2 here unless
//! the `iceoryx2` feature is on (it adds the `ZeroCopySend` derive to the shared-memory types);
//! the glue that opens services lives in `dexrig-ipc-schema`, which re-exports all of this.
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

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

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
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("DexrigFrameHeader")
)]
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
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("DexrigTruthMessage")
)]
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

/// Most objects a [`PoseMessage`] carries.
pub const MAX_POSE_OBJECTS: usize = 8;

/// Fit quality of one model in a [`PoseMessage`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("DexrigFitQuality")
)]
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
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("DexrigPoseMessage")
)]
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
