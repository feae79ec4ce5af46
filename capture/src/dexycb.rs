//! The DexYCB source: publishes one camera (serial) of a DexYCB sequence folder at its frame
//! rate, and the sequence's annotation as ground truth.
//!
//! Layout read (dex-ycb-toolkit; see `docs/datasets.md` and dex-ycb-toolkit's `dex_ycb.py`):
//!
//! ```text
//! <root>/calibration/intrinsics/<serial>_<W>x<H>.yml          colour intrinsics (apply to aligned depth)
//! <root>/calibration/extrinsics_<meta.extrinsics>/extrinsics.yml
//! <root>/<subject>/<sequence>/meta.yml                         serials, num_frames, ycb_ids, mano_sides, …
//! <root>/<subject>/<sequence>/pose.npz                         pose_y, pose_m (world = master camera frame)
//! <root>/<subject>/<sequence>/<serial>/aligned_depth_to_color_%06d.png   16-bit grey, mm
//! ```
//!
//! With truth on, `<serial>/labels_%06d.npz` (`joint_3d`), where present, gives the hand
//! keypoints.
//!
//! Frame slot `s` shows frame `s mod num_frames` when looping, else frame `s` until
//! [`SourceError::End`]. The frame counter is the slot (it keeps rising across loops) and the
//! device timestamp is `slot × period` (ns).

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use dexrig_fit::camera::Camera;
use dexrig_ipc_schema::{TruthMessage, MAX_TRUTH_OBJECTS, SCHEMA_MAGIC, SCHEMA_VERSION};

use crate::calibration::{
    parse_extrinsics, parse_intrinsics, CalibrationError, MAX_CALIBRATION_BYTES,
};
use crate::source::{FrameMeta, Source, SourceError, SourceInfo};

/// `pose_y` row meaning "no pose": identity quaternion (x, y, z, w), zero translation.
pub const NO_POSE: [f64; 7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];

/// DexYCB source settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DexYcbConfig {
    /// The sequence folder (holds `meta.yml`).
    pub sequence: PathBuf,
    /// The camera to publish.
    pub serial: String,
    /// The `calibration` folder (default: `<sequence>/../../calibration`).
    pub calibration: Option<PathBuf>,
    /// Image width (px): selects `<serial>_<W>x<H>.yml`; every PNG must have it.
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Start again after the last frame instead of ending.
    pub looping: bool,
    /// Load `pose.npz` and provide ground truth ([`Source::truth`]).
    pub truth: bool,
}

impl DexYcbConfig {
    /// Defaults: 640×480, 30 fps, no loop, no truth, calibration beside the subject folders.
    pub fn new(sequence: impl Into<PathBuf>, serial: &str) -> Self {
        Self {
            sequence: sequence.into(),
            serial: serial.to_owned(),
            calibration: None,
            width: 640,
            height: 480,
            fps: 30.0,
            looping: false,
            truth: false,
        }
    }
}

/// Most frames a `meta.yml` may declare (`num_frames`): 1,000,000, 9 h at 30 fps. A DexYCB
/// sequence has 72; 4,294,967,295 made the import walk 4 G frames looking for depth PNGs.
pub const MAX_FRAMES: u32 = 1_000_000;

/// DexYCB errors; each names the file and the field, array or serial.
#[derive(Debug, thiserror::Error)]
pub enum DexYcbError {
    /// A file could not be read (missing, permissions).
    #[error("{path}: cannot read {what}: {cause}")]
    Io {
        /// File.
        path: String,
        /// What the file is.
        what: String,
        /// Cause (in the message only, not also a `source()`, so `{:#}` prints it once).
        cause: std::io::Error,
    },
    /// Not a regular file (a FIFO, device or directory), or unreadable
    /// ([`dexrig_files`]'s rule; the message names the file, and there is no `source()`).
    #[error(transparent)]
    File(dexrig_files::FileError),
    /// Not valid YAML for its schema (the message names the key).
    #[error("{path}: {message}")]
    Yaml {
        /// File.
        path: String,
        /// Parser message.
        message: String,
    },
    /// A field with a bad value.
    #[error("{path}: field '{field}': {message}")]
    Field {
        /// File.
        path: String,
        /// Field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The serial is unknown to the sequence or its calibration.
    #[error("camera {serial}: {message} ({path})")]
    Serial {
        /// Camera.
        serial: String,
        /// File that lacks it.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A depth PNG that cannot be used.
    #[error("{path}: {message}")]
    Png {
        /// File.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A `pose.npz` array that is missing or malformed.
    #[error("{path}: array '{array}': {message}")]
    Npz {
        /// File.
        path: String,
        /// Array.
        array: String,
        /// What is wrong.
        message: String,
    },
    /// A calibration file error.
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
}

impl From<DexYcbError> for SourceError {
    fn from(e: DexYcbError) -> Self {
        SourceError::Source(Box::new(e))
    }
}

/// `meta.yml` of a sequence (unknown keys are ignored).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct SequenceMeta {
    /// The cameras, in DexYCB order.
    pub serials: Vec<String>,
    /// Frames per camera.
    pub num_frames: u32,
    /// YCB object ids (1–21, toolkit order), one per `pose_y` object.
    pub ycb_ids: Vec<u32>,
    /// Index into `ycb_ids` of the grasped object.
    #[serde(default)]
    pub ycb_grasp_ind: Option<u32>,
    /// `right` / `left`, one per `pose_m` hand.
    pub mano_sides: Vec<String>,
    /// Subject calibration names (`calibration/mano_<name>/mano.yml`).
    pub mano_calib: Vec<String>,
    /// Extrinsics name (`calibration/extrinsics_<name>/extrinsics.yml`).
    pub extrinsics: String,
}

/// Largest YAML file read (`meta.yml`, intrinsics, extrinsics): 1 MiB,
/// [`MAX_CALIBRATION_BYTES`] (DexYCB's are about 1 KB). A larger file is refused by its
/// size before it is read.
pub const MAX_YAML_BYTES: usize = MAX_CALIBRATION_BYTES;

/// Largest depth PNG file read: 64 MiB. A DexYCB depth frame (640×480, 16-bit) is under
/// 1 MB; even an uncompressed 4096×4096 16-bit PNG is 32 MiB. The decoder's own allocations
/// are bounded by the expected size (checked against the header before decoding) and by the
/// `png` crate's 64 MiB limit.
pub const MAX_DEPTH_PNG_BYTES: u64 = 64 << 20;

/// Most values one npz array may hold for these readers: 2²⁴ (128 MiB as f64). The shape
/// in an array's header is checked against it (and against the shape the caller expects)
/// before any data is read, so a compressed member cannot make the reader inflate without
/// bound. DexYCB's largest (`pose_m`, frames × hands × 51) holds about 10⁴.
pub const MAX_NPZ_VALUES: u64 = 1 << 24;

/// Largest npz file opened (`pose.npz`, `labels_*.npz`): 512 MiB, refused by its size before
/// the archive is read. Two arrays of [`MAX_NPZ_VALUES`] f64 values stored uncompressed are
/// 256 MiB; DexYCB's `pose.npz` is under 1 MB and a `labels_*.npz` about 100 KB.
pub const MAX_NPZ_FILE_BYTES: u64 = 512 << 20;

/// Largest `.npy` header accepted (numpy's own `max_header_size` default is 10 000).
const MAX_NPY_HEADER_BYTES: u64 = 10_000;

/// Deepest bracket nesting accepted in a `.npy` header (a shape is 2 levels).
const MAX_NPY_HEADER_NESTING: usize = 16;

/// [`dexrig_files::open_regular`] for the file `what`: a regular file only (a FIFO, device
/// or directory refused without blocking, [`DexYcbError::File`]); a missing or unreadable one
/// is [`DexYcbError::Io`] ("cannot read …").
fn open_regular(path: &Path, what: &str) -> Result<File, DexYcbError> {
    dexrig_files::open_regular(path, what).map_err(|e| match e {
        dexrig_files::FileError::Io { cause, .. } => DexYcbError::Io {
            path: path.display().to_string(),
            what: what.to_owned(),
            cause,
        },
        other => DexYcbError::File(other),
    })
}

/// A YAML file's text (`what` names it): through the one file-reading rule
/// ([`dexrig_files::open_regular`]: a regular file only, a FIFO or device refused without
/// blocking), refused over [`MAX_YAML_BYTES`] by its size, and capped while reading.
fn read_text(path: &Path, what: &str) -> Result<String, DexYcbError> {
    use std::io::Read;
    let name = path.display().to_string();
    let io = |cause| DexYcbError::Io {
        path: name.clone(),
        what: what.to_owned(),
        cause,
    };
    let too_big = |len: u64| DexYcbError::Field {
        path: name.clone(),
        field: "*".into(),
        message: format!(
            "the file has {len} bytes, more than the {MAX_YAML_BYTES}-byte cap for {what} \
             (MAX_YAML_BYTES)"
        ),
    };
    let file = open_regular(path, what)?;
    let len = file.metadata().map_err(io)?.len();
    if len > MAX_YAML_BYTES as u64 {
        return Err(too_big(len));
    }
    let mut text = String::new();
    file.take(MAX_YAML_BYTES as u64 + 1)
        .read_to_string(&mut text)
        .map_err(io)?;
    if text.len() > MAX_YAML_BYTES {
        return Err(too_big(text.len() as u64));
    }
    Ok(text)
}

/// Reads and checks a sequence's `meta.yml` at `path` (a regular file of at most
/// [`MAX_YAML_BYTES`], refused by its size before reading and capped while reading; a FIFO or
/// device is refused without blocking), then [`parse_meta`].
///
/// # Errors
/// As [`parse_meta`], and the file is missing, not a regular file, or too large.
pub fn load_meta(path: &Path) -> Result<SequenceMeta, DexYcbError> {
    parse_meta(&read_text(path, "meta.yml")?, &path.display().to_string())
}

/// Parses and checks a `meta.yml`.
///
/// # Errors
/// Malformed YAML or a missing key ([`DexYcbError::Yaml`]); text over [`MAX_YAML_BYTES`],
/// no serials, zero frames, a
/// `ycb_grasp_ind` outside `ycb_ids`, or hand lists of different lengths or sides other
/// than `right`/`left` ([`DexYcbError::Field`]).
pub fn parse_meta(text: &str, path: &str) -> Result<SequenceMeta, DexYcbError> {
    if text.len() > MAX_YAML_BYTES {
        return Err(DexYcbError::Field {
            path: path.to_owned(),
            field: "*".into(),
            message: format!(
                "{} bytes, more than the {MAX_YAML_BYTES}-byte cap (MAX_YAML_BYTES)",
                text.len()
            ),
        });
    }
    let m: SequenceMeta = serde_saphyr::from_str(text).map_err(|e| DexYcbError::Yaml {
        path: path.to_owned(),
        message: dexrig_rig::calibration::yaml_error_text(&e),
    })?;
    let field = |field: &str, message: String| DexYcbError::Field {
        path: path.to_owned(),
        field: field.to_owned(),
        message,
    };
    if m.serials.is_empty() {
        return Err(field("serials", "no cameras listed".into()));
    }
    if m.num_frames == 0 {
        return Err(field("num_frames", "0 frames".into()));
    }
    if m.num_frames > MAX_FRAMES {
        return Err(field(
            "num_frames",
            format!(
                "{} frames, more than the cap of {MAX_FRAMES} (MAX_FRAMES, 9 h at 30 fps; a \
                 DexYCB sequence has 72)",
                m.num_frames
            ),
        ));
    }
    if let Some(g) = m.ycb_grasp_ind {
        if g as usize >= m.ycb_ids.len() {
            return Err(field(
                "ycb_grasp_ind",
                format!("{g} but ycb_ids has {} objects", m.ycb_ids.len()),
            ));
        }
    }
    if m.mano_sides.len() != m.mano_calib.len() {
        return Err(field(
            "mano_calib",
            format!(
                "{} entries for {} mano_sides",
                m.mano_calib.len(),
                m.mano_sides.len()
            ),
        ));
    }
    if let Some(s) = m.mano_sides.iter().find(|s| *s != "right" && *s != "left") {
        return Err(field(
            "mano_sides",
            format!("'{s}' is neither 'right' nor 'left'"),
        ));
    }
    Ok(m)
}

/// Reads a DexYCB depth PNG (16-bit greyscale, mm) of exactly `width × height` into `out`
/// (row-major), using `scratch` for the decoded bytes.
///
/// # Errors
/// A missing or undecodable file, one over [`MAX_DEPTH_PNG_BYTES`], another size, bit depth
/// or colour type (the error says what was found and what is needed; all checked from the
/// header before the image is decoded), or `out` of the wrong length.
pub fn read_depth_png(
    path: &Path,
    width: u32,
    height: u32,
    out: &mut [u16],
    scratch: &mut Vec<u8>,
) -> Result<(), DexYcbError> {
    let name = path.display().to_string();
    let bad = |message: String| DexYcbError::Png {
        path: name.clone(),
        message,
    };
    let io = |cause| DexYcbError::Io {
        path: name.clone(),
        what: "depth PNG".into(),
        cause,
    };
    let file = open_regular(path, "depth PNG")?;
    let len = file.metadata().map_err(io)?.len();
    if len > MAX_DEPTH_PNG_BYTES {
        return Err(bad(format!(
            "{len} bytes, more than the {MAX_DEPTH_PNG_BYTES}-byte cap (MAX_DEPTH_PNG_BYTES)"
        )));
    }
    let mut reader = png::Decoder::new(BufReader::new(file))
        .read_info()
        .map_err(|e| bad(format!("not a readable PNG: {e}")))?;
    let info = reader.info();
    let (w, h, depth, colour) = (info.width, info.height, info.bit_depth, info.color_type);
    if depth != png::BitDepth::Sixteen || colour != png::ColorType::Grayscale {
        return Err(bad(format!(
            "{}-bit {colour:?}; depth must be 16-bit greyscale (mm)",
            depth as u8
        )));
    }
    if (w, h) != (width, height) {
        return Err(bad(format!(
            "{w}x{h}; the intrinsics are for {width}x{height}"
        )));
    }
    let n = width as usize * height as usize;
    if out.len() != n {
        return Err(bad(format!("buffer of {} pixels for {n}", out.len())));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| bad("image too large".into()))?;
    scratch.resize(size, 0);
    let frame = reader
        .next_frame(scratch)
        .map_err(|e| bad(format!("cannot decode: {e}")))?;
    let row = frame.line_size;
    if row < 2 * width as usize || scratch.len() < row * height as usize {
        return Err(bad(format!("decoded rows of {row} bytes for {width} px")));
    }
    for (y, dst) in out.chunks_exact_mut(width as usize).enumerate() {
        let src = &scratch[y * row..y * row + 2 * width as usize];
        for (d, s) in dst.iter_mut().zip(src.chunks_exact(2)) {
            // PNG stores 16-bit samples big endian.
            *d = u16::from_be_bytes([s[0], s[1]]);
        }
    }
    Ok(())
}

/// Checks the `.npy` member `array` of `npz` before `npyz` parses it: its header length
/// (at most [`MAX_NPY_HEADER_BYTES`]; `npyz` would allocate whatever a version 2/3 header
/// claims, up to 4 GiB) and bracket nesting (at most [`MAX_NPY_HEADER_NESTING`]; the header
/// parser recurses). `Ok(false)` when the archive has no such member.
fn check_npy_header(
    npz: &mut npyz::npz::NpzArchive<BufReader<File>>,
    array: &str,
) -> Result<bool, String> {
    use std::io::Read;
    let entry = format!("{array}.npy");
    if !npz.array_names().any(|n| n == array) {
        return Ok(false);
    }
    let mut member = npz
        .zip_archive()
        .by_name(&entry)
        .map_err(|e| format!("unreadable: {e}"))?;
    let mut pre = [0_u8; 12];
    member
        .read_exact(&mut pre[..10])
        .map_err(|e| format!("unreadable header: {e}"))?;
    if &pre[..6] != b"\x93NUMPY" {
        return Err("not a .npy member (no \\x93NUMPY magic)".into());
    }
    let header_len = match pre[6] {
        1 => u64::from(u16::from_le_bytes([pre[8], pre[9]])),
        2 | 3 => {
            member
                .read_exact(&mut pre[10..12])
                .map_err(|e| format!("unreadable header: {e}"))?;
            u64::from(u32::from_le_bytes([pre[8], pre[9], pre[10], pre[11]]))
        }
        v => return Err(format!(".npy format version {v}; expected 1, 2 or 3")),
    };
    if header_len > MAX_NPY_HEADER_BYTES {
        return Err(format!(
            "a {header_len}-byte .npy header, more than {MAX_NPY_HEADER_BYTES}"
        ));
    }
    let mut header = Vec::new();
    member
        .take(header_len)
        .read_to_end(&mut header)
        .map_err(|e| format!("unreadable header: {e}"))?;
    let mut depth = 0_usize;
    for b in header {
        match b {
            b'(' | b'[' | b'{' => {
                depth += 1;
                if depth > MAX_NPY_HEADER_NESTING {
                    return Err(format!(
                        ".npy header nested deeper than {MAX_NPY_HEADER_NESTING} brackets"
                    ));
                }
            }
            b')' | b']' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    Ok(true)
}

/// One npz array, as f64 (stored as float32 or float64), with its shape. The header is
/// checked first ([`check_npy_header`]), then the shape: at most [`MAX_NPZ_VALUES`] values,
/// and `check_shape` (the caller's expected shape; its error message says what it wants).
/// Only then is the data read.
fn npz_array(
    npz: &mut npyz::npz::NpzArchive<BufReader<File>>,
    path: &str,
    array: &str,
    check_shape: impl FnOnce(&[u64]) -> Result<(), DexYcbError>,
) -> Result<(Vec<u64>, Vec<f64>), DexYcbError> {
    let bad = |message: String| DexYcbError::Npz {
        path: path.to_owned(),
        array: array.to_owned(),
        message,
    };
    let names: Vec<String> = npz.array_names().map(str::to_owned).collect();
    let missing = || bad(format!("missing (arrays: [{}])", names.join(", ")));
    if !check_npy_header(npz, array).map_err(bad)? {
        return Err(missing());
    }
    let arr = npz
        .by_name(array)
        .map_err(|e| bad(format!("unreadable: {e}")))?
        .ok_or_else(missing)?;
    if arr.order() != npyz::Order::C {
        return Err(bad("Fortran order; expected C order".into()));
    }
    let shape = arr.shape().to_vec();
    let values = shape
        .iter()
        .try_fold(1_u64, |acc, &d| acc.checked_mul(d))
        .filter(|&n| n <= MAX_NPZ_VALUES);
    if values.is_none() {
        return Err(bad(format!(
            "shape {shape:?} holds more than {MAX_NPZ_VALUES} values (MAX_NPZ_VALUES)"
        )));
    }
    check_shape(&shape)?;
    let dtype = arr.dtype().descr();
    let data = match arr.try_data::<f64>() {
        Ok(r) => r.collect::<std::io::Result<Vec<f64>>>(),
        Err(arr) => match arr.try_data::<f32>() {
            Ok(r) => r
                .map(|x| x.map(f64::from))
                .collect::<std::io::Result<Vec<f64>>>(),
            Err(_) => return Err(bad(format!("dtype {dtype}; expected float32 or float64"))),
        },
    }
    .map_err(|e| bad(format!("unreadable data: {e}")))?;
    Ok((shape, data))
}

/// Opens an npz archive (`what` names it in errors): a regular file only
/// ([`dexrig_files::open_regular`]), of at most [`MAX_NPZ_FILE_BYTES`] (checked before the zip
/// reader sees it, so the directory it allocates for is bounded by the file).
fn open_npz(
    path: &Path,
    name: &str,
    what: &str,
) -> Result<npyz::npz::NpzArchive<BufReader<File>>, DexYcbError> {
    let file = open_regular(path, what)?;
    let len = file.metadata().map_err(|cause| DexYcbError::Io {
        path: name.to_owned(),
        what: what.to_owned(),
        cause,
    })?;
    let len = len.len();
    if len > MAX_NPZ_FILE_BYTES {
        return Err(DexYcbError::Npz {
            path: name.to_owned(),
            array: "*".into(),
            message: format!(
                "{len} bytes, more than the {MAX_NPZ_FILE_BYTES}-byte cap (MAX_NPZ_FILE_BYTES)"
            ),
        });
    }
    npyz::npz::NpzArchive::new(BufReader::new(file)).map_err(|e| DexYcbError::Npz {
        path: name.to_owned(),
        array: "*".into(),
        message: format!("not an npz archive: {e}"),
    })
}

/// How far a `pose_y` quaternion's norm may be from 1 (DexYCB's are normalised float32s,
/// about 1e-7 off): the rig's rotation tolerance, [`dexrig_rig::limits::ROTATION_TOLERANCE`].
pub const QUATERNION_NORM_TOLERANCE: f64 = dexrig_rig::limits::ROTATION_TOLERANCE;

/// The names of a `pose_y` row's values, for errors.
const POSE7_FIELDS: [&str; 7] = ["qx", "qy", "qz", "qw", "tx", "ty", "tz"];
const POSE34_FIELDS: [&str; 12] = [
    "R[0][0]", "R[0][1]", "R[0][2]", "t[0]", "R[1][0]", "R[1][1]", "R[1][2]", "t[1]", "R[2][0]",
    "R[2][1]", "R[2][2]", "t[2]",
];

/// One `pose_y` row (7 values `qx qy qz qw tx ty tz`, or 12 of a row-major `[R|t]`) as a
/// pose, checked at the door: every value finite, the quaternion of unit norm (within
/// [`QUATERNION_NORM_TOLERANCE`]) or the 3x3 part a rotation
/// ([`dexrig_rig::limits::check_rotation`]), the translation within the rig's
/// ±[`dexrig_rig::limits::MAX_TRANSLATION_M`]. An all-zero row is DexYCB's "no pose"
/// ([`NO_POSE`]). The error names the field (`qw`, `R[1][2]`, `t[0]`).
fn pose_of_row(v: &[f64]) -> Result<[f64; 7], String> {
    if v.iter().all(|x| *x == 0.0) {
        return Ok(NO_POSE);
    }
    let fields: &[&str] = if v.len() == 7 {
        &POSE7_FIELDS
    } else {
        &POSE34_FIELDS
    };
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(format!(
            "field '{}' is {}: not a finite number",
            fields.get(i).copied().unwrap_or("?"),
            v[i]
        ));
    }
    let (q, t) = if v.len() == 7 {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]).sqrt();
        if (n - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(format!(
                "fields 'qx qy qz qw': the quaternion's norm is {n:.6}, not 1 (tolerance \
                 {QUATERNION_NORM_TOLERANCE:e}): not a rotation"
            ));
        }
        ([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]])
    } else {
        let r = nalgebra::Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
        dexrig_rig::limits::check_rotation(&r).map_err(|e| format!("fields 'R': {e}"))?;
        let c = dexrig_fit::math::nearest_rotation(&r).coords; // x, y, z, w
        ([c.x, c.y, c.z, c.w], [v[3], v[7], v[11]])
    };
    dexrig_rig::limits::check_translation(t).map_err(|e| format!("fields 't': {e}"))?;
    Ok([q[0], q[1], q[2], q[3], t[0], t[1], t[2]])
}

/// The annotation of a sequence, per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SequencePoses {
    /// Object poses `T_world_object` (quaternion x, y, z, w, translation m), the first
    /// [`MAX_TRUTH_OBJECTS`] objects; [`NO_POSE`] where unannotated.
    pub objects: Vec<[[f64; 7]; MAX_TRUTH_OBJECTS]>,
    /// Objects used per frame (≤ [`MAX_TRUTH_OBJECTS`]).
    pub object_count: usize,
    /// Objects in the file (may exceed [`MAX_TRUTH_OBJECTS`]).
    pub objects_in_file: usize,
    /// The first hand's `pose_m` row (51 values, DexYCB convention; all zero = no pose).
    pub hand: Vec<[f64; 51]>,
    /// Every object's pose per frame (`objects_in_file` each; same layout as `objects`).
    pub all_objects: Vec<Vec<[f64; 7]>>,
}

/// Loads `pose.npz`: `pose_y` as `[F, O, 7]` (quaternion x y z w + translation, as the
/// toolkit's `pose.npz`) or `[F, O, 3, 4]` (row-major `[R|t]`, as `labels_*.npz`), and
/// `pose_m` as `[F, H, 51]`, with `F = num_frames`, `O = len(ycb_ids)`, `H = len(mano_sides)`.
///
/// Every value is checked at the door (the error names the file, the array, the frame and
/// the field): `pose_y` finite, each quaternion of unit norm or each 3x3 part a rotation, each
/// translation within the rig's limit (an all-zero row is [`NO_POSE`]); `pose_m` finite.
///
/// # Errors
/// A missing file or array, another dtype than float32/float64, or another shape (checked
/// from the array's header before its data is read; see [`MAX_NPZ_VALUES`]); a file that is
/// not a regular file or is over [`MAX_NPZ_FILE_BYTES`]; a value as above.
pub fn load_poses(path: &Path, meta: &SequenceMeta) -> Result<SequencePoses, DexYcbError> {
    let name = path.display().to_string();
    let mut npz = open_npz(path, &name, "pose.npz")?;
    let f = u64::from(meta.num_frames);
    let o = meta.ycb_ids.len() as u64;
    let h = meta.mano_sides.len() as u64;
    let shape_err = |array: &str, shape: &[u64], want: &str| DexYcbError::Npz {
        path: name.clone(),
        array: array.to_owned(),
        message: format!("shape {shape:?}; expected {want} (num_frames {f}, from meta.yml)"),
    };
    let (ys, y) = npz_array(&mut npz, &name, "pose_y", |ys| match ys {
        [a, b, 7] | [a, b, 3, 4] if *a == f && *b == o => Ok(()),
        _ => Err(shape_err(
            "pose_y",
            ys,
            &format!("[{f}, {o}, 7] or [{f}, {o}, 3, 4] ({o} ycb_ids)"),
        )),
    })?;
    let per_obj = if ys.len() == 3 { 7 } else { 12 };
    let (_, m) = npz_array(&mut npz, &name, "pose_m", |ms| {
        if ms != [f, h, 51] || h == 0 {
            return Err(shape_err(
                "pose_m",
                ms,
                &format!("[{f}, {h}, 51] ({h} mano_sides, at least 1)"),
            ));
        }
        Ok(())
    })?;
    let count = (o as usize).min(MAX_TRUTH_OBJECTS);
    let mut objects = Vec::with_capacity(f as usize);
    let mut all_objects = Vec::with_capacity(f as usize);
    for (fi, frame) in y
        .chunks_exact((o as usize * per_obj).max(1))
        .take(f as usize)
        .enumerate()
    {
        let all: Vec<[f64; 7]> = frame
            .chunks_exact(per_obj)
            .enumerate()
            .map(|(k, v)| {
                pose_of_row(v).map_err(|m| DexYcbError::Npz {
                    path: name.clone(),
                    array: "pose_y".into(),
                    message: format!("frame {fi}, object {k} (ycb_ids[{k}]): {m}"),
                })
            })
            .collect::<Result<_, _>>()?;
        let mut poses = [NO_POSE; MAX_TRUTH_OBJECTS];
        for (p, v) in poses.iter_mut().zip(&all) {
            *p = *v;
        }
        objects.push(poses);
        all_objects.push(all);
    }
    let mut hand = Vec::with_capacity(f as usize);
    for (fi, frame) in m.chunks_exact(h as usize * 51).take(f as usize).enumerate() {
        if let Some(i) = frame.iter().position(|x| !x.is_finite()) {
            return Err(DexYcbError::Npz {
                path: name.clone(),
                array: "pose_m".into(),
                message: format!(
                    "frame {fi}, hand {}, value {}: {} is not a finite number",
                    i / 51,
                    i % 51,
                    frame[i]
                ),
            });
        }
        let mut a = [0.0; 51];
        a.copy_from_slice(&frame[..51]);
        hand.push(a);
    }
    if o as usize > MAX_TRUTH_OBJECTS {
        tracing::warn!(file = %name, objects = o, kept = MAX_TRUTH_OBJECTS, "more objects than the truth message carries; publishing the first ones");
    }
    Ok(SequencePoses {
        objects,
        object_count: count,
        objects_in_file: o as usize,
        hand,
        all_objects,
    })
}

/// One camera of a DexYCB sequence.
pub struct DexYcbSource {
    cfg: DexYcbConfig,
    meta: SequenceMeta,
    camera: Camera,
    camera_index: usize,
    poses: Option<SequencePoses>,
    /// Per frame: the 21 hand keypoints (m, world) from `labels_%06d.npz`, zero where absent.
    keypoints: Vec<[[f64; 3]; 21]>,
    scratch: Vec<u8>,
}

impl DexYcbSource {
    /// Opens the sequence for `cfg.serial`: reads and checks `meta.yml`, the camera's
    /// intrinsics and extrinsics, that every depth PNG exists, the first one's format, and
    /// (with `cfg.truth`) `pose.npz`.
    ///
    /// # Errors
    /// Every [`DexYcbError`], naming the file and the field, array or serial.
    pub fn open(cfg: DexYcbConfig) -> Result<Self, DexYcbError> {
        let meta_path = cfg.sequence.join("meta.yml");
        let meta = load_meta(&meta_path)?;
        let camera_index = meta
            .serials
            .iter()
            .position(|s| *s == cfg.serial)
            .ok_or_else(|| DexYcbError::Serial {
                serial: cfg.serial.clone(),
                path: meta_path.display().to_string(),
                message: format!(
                    "not in the sequence's serials [{}]",
                    meta.serials.join(", ")
                ),
            })?;
        let calib = cfg
            .calibration
            .clone()
            .unwrap_or_else(|| cfg.sequence.join("..").join("..").join("calibration"));
        let ip = calib
            .join("intrinsics")
            .join(format!("{}_{}x{}.yml", cfg.serial, cfg.width, cfg.height));
        if !ip.is_file() {
            return Err(DexYcbError::Serial {
                serial: cfg.serial.clone(),
                path: ip.display().to_string(),
                message: format!("no intrinsics file for {}x{}", cfg.width, cfg.height),
            });
        }
        let intrinsics = parse_intrinsics(
            &read_text(&ip, "intrinsics")?,
            &ip.display().to_string(),
            cfg.width,
            cfg.height,
        )?;
        let ep = calib
            .join(format!("extrinsics_{}", meta.extrinsics))
            .join("extrinsics.yml");
        let ext = parse_extrinsics(
            &read_text(&ep, "extrinsics (meta.yml field 'extrinsics')")?,
            &ep.display().to_string(),
        )?;
        let pose = *ext
            .cameras
            .get(&cfg.serial)
            .ok_or_else(|| DexYcbError::Serial {
                serial: cfg.serial.clone(),
                path: ep.display().to_string(),
                message: "no extrinsics for this camera".into(),
            })?;
        let mut s = Self {
            camera: Camera {
                serial: cfg.serial.clone(),
                intrinsics,
                pose,
            },
            camera_index,
            poses: None,
            keypoints: Vec::new(),
            scratch: Vec::new(),
            meta,
            cfg,
        };
        for f in 0..s.meta.num_frames {
            let p = s.depth_path(f);
            if std::fs::symlink_metadata(&p).is_ok() {
                // There, but perhaps a FIFO, device or folder: named as such, never read.
                dexrig_files::open_regular(&p, &format!("the depth PNG of frame {f}"))
                    .map_err(DexYcbError::File)?;
            } else {
                return Err(DexYcbError::Io {
                    path: p.display().to_string(),
                    what: format!("depth PNG of frame {f}"),
                    cause: std::io::Error::from(std::io::ErrorKind::NotFound),
                });
            }
        }
        let mut first = vec![0u16; s.cfg.width as usize * s.cfg.height as usize];
        read_depth_png(
            &s.depth_path(0),
            s.cfg.width,
            s.cfg.height,
            &mut first,
            &mut s.scratch,
        )?;
        if s.cfg.truth {
            s.poses = Some(load_poses(&s.cfg.sequence.join("pose.npz"), &s.meta)?);
            s.keypoints = s.load_keypoints()?;
        }
        Ok(s)
    }

    /// `<sequence>/<serial>/aligned_depth_to_color_<frame:06>.png`.
    pub fn depth_path(&self, frame: u32) -> PathBuf {
        self.cfg
            .sequence
            .join(&self.cfg.serial)
            .join(format!("aligned_depth_to_color_{frame:06}.png"))
    }

    /// `<sequence>/<serial>/labels_<frame:06>.npz`.
    pub fn labels_path(&self, frame: u32) -> PathBuf {
        self.cfg
            .sequence
            .join(&self.cfg.serial)
            .join(format!("labels_{frame:06}.npz"))
    }

    /// The hand keypoints of every frame from `labels_%06d.npz`'s `joint_3d` (`[1, 21, 3]`,
    /// m, this camera's frame; −1 where the hand is unannotated), moved to the world frame
    /// with the camera's extrinsics. A frame without a labels file, or unannotated, gets
    /// zeros.
    ///
    /// # Errors
    /// A labels file that is not an npz, lacks `joint_3d`, or has another shape.
    fn load_keypoints(&self) -> Result<Vec<[[f64; 3]; 21]>, DexYcbError> {
        let mut out = Vec::with_capacity(self.meta.num_frames as usize);
        let mut found = 0usize;
        for f in 0..self.meta.num_frames {
            let kp = frame_keypoints(&self.labels_path(f), &self.camera.pose)?;
            found += usize::from(kp.is_some());
            out.push(kp.unwrap_or([[0.0; 3]; 21]));
        }
        tracing::info!(camera = %self.cfg.serial, frames_with_keypoints = found, frames = self.meta.num_frames, "hand keypoints from labels_*.npz");
        Ok(out)
    }

    /// The sequence's `meta.yml`.
    pub fn meta(&self) -> &SequenceMeta {
        &self.meta
    }

    /// The camera: intrinsics (colour, which apply to aligned depth) and `T_world_camera`.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The camera's index in `meta.yml`'s serials.
    pub fn camera_index(&self) -> usize {
        self.camera_index
    }

    /// The annotation, when loaded (`cfg.truth`).
    pub fn poses(&self) -> Option<&SequencePoses> {
        self.poses.as_ref()
    }

    /// The frame shown at `slot`, or `None` past the end without looping.
    pub fn frame_of(&self, slot: u64) -> Option<u32> {
        let n = u64::from(self.meta.num_frames);
        if self.cfg.looping {
            u32::try_from(slot % n).ok()
        } else if slot < n {
            u32::try_from(slot).ok()
        } else {
            None
        }
    }
}

/// One frame's hand keypoints from a `labels_%06d.npz` (`joint_3d`, `[1, 21, 3]`, m, the
/// camera's frame; −1 where unannotated), moved to the world frame by `T_world_camera`;
/// `None` when the file is absent or the hand unannotated.
///
/// # Errors
/// A labels file that is not a regular file, is over [`MAX_NPZ_FILE_BYTES`], is not an npz,
/// lacks `joint_3d`, has another shape, or a coordinate that is not finite or is beyond the
/// rig's limit (the error names the file, the keypoint and the coordinate).
pub fn frame_keypoints(
    path: &Path,
    t_world_camera: &dexrig_fit::math::Pose,
) -> Result<Option<[[f64; 3]; 21]>, DexYcbError> {
    if !path.exists() {
        return Ok(None);
    }
    let name = path.display().to_string();
    let mut npz = open_npz(path, &name, "labels npz")?;
    let (_, v) = npz_array(&mut npz, &name, "joint_3d", |shape| {
        if matches!(shape, [h, 21, 3] if *h >= 1) {
            Ok(())
        } else {
            Err(DexYcbError::Npz {
                path: name.clone(),
                array: "joint_3d".into(),
                message: format!("shape {shape:?}; expected [1, 21, 3]"),
            })
        }
    })?;
    for (i, x) in v.iter().take(63).enumerate() {
        if !(x.is_finite() && x.abs() <= dexrig_rig::limits::MAX_TRANSLATION_M) {
            return Err(DexYcbError::Npz {
                path: name,
                array: "joint_3d".into(),
                message: format!(
                    "keypoint {}, coordinate {}: {x:e} m is not a finite number within ±{} m \
                     (the rig's MAX_TRANSLATION_M)",
                    i / 3,
                    ["x", "y", "z"][i % 3],
                    dexrig_rig::limits::MAX_TRANSLATION_M
                ),
            });
        }
    }
    if v.iter().take(63).all(|x| *x == -1.0) {
        return Ok(None);
    }
    let mut kp = [[0.0; 3]; 21];
    for (k, p) in kp.iter_mut().zip(v.chunks_exact(3)) {
        let w = t_world_camera * nalgebra::Point3::new(p[0], p[1], p[2]);
        *k = [w.x, w.y, w.z];
    }
    Ok(Some(kp))
}

impl Source for DexYcbSource {
    fn info(&self) -> SourceInfo {
        SourceInfo {
            serial: self.cfg.serial.clone(),
            width: self.cfg.width,
            height: self.cfg.height,
            depth_unit_m: 0.001,
            fps: self.cfg.fps,
            simulated: false,
            replayed: true,
        }
    }

    fn next_frame(&mut self, slot: u64, out: &mut [u16]) -> Result<FrameMeta, SourceError> {
        let Some(f) = self.frame_of(slot) else {
            return Err(SourceError::End {
                serial: self.cfg.serial.clone(),
            });
        };
        let path = self.depth_path(f);
        if out.len() != self.cfg.width as usize * self.cfg.height as usize {
            return Err(SourceError::Buffer {
                serial: self.cfg.serial.clone(),
                got: out.len(),
                want: self.cfg.width as usize * self.cfg.height as usize,
            });
        }
        read_depth_png(
            &path,
            self.cfg.width,
            self.cfg.height,
            out,
            &mut self.scratch,
        )?;
        let period_ns = 1e9 / self.cfg.fps.max(0.1);
        Ok(FrameMeta {
            device_frame_counter: slot,
            device_timestamp_ns: (slot as f64 * period_ns) as u64,
            host_capture_ns: None,
        })
    }

    /// The annotation of the frame at `slot` (world = the master camera's frame, m):
    /// `object_poses` from `pose_y` (the first [`MAX_TRUTH_OBJECTS`] objects; [`NO_POSE`]
    /// where unannotated), and `hand_params` = the first hand's `pose_m` **verbatim**:
    /// `[0:3]` global axis-angle, `[3:48]` MANO **PCA coefficients** (not the 45 joint
    /// axis-angles the sim publishes; θ = hands_mean + c·hands_components needs the MANO
    /// file), `[48:51]` translation (m, DexYCB's root-joint convention); all zero = no hand
    /// pose. `keypoints` are this camera's `labels_%06d.npz` `joint_3d` in the world frame
    /// (DexYCB's 21-joint order), all zero where there is no labels file or no annotation.
    fn truth(&self, slot: u64) -> Option<TruthMessage> {
        let p = self.poses.as_ref()?;
        let f = self.frame_of(slot)? as usize;
        Some(TruthMessage {
            magic: SCHEMA_MAGIC,
            version: SCHEMA_VERSION,
            object_count: u16::try_from(p.object_count).unwrap_or(0),
            frame_slot: slot,
            hand_params: *p.hand.get(f)?,
            keypoints: self.keypoints.get(f).copied().unwrap_or([[0.0; 3]; 21]),
            object_poses: *p.objects.get(f)?,
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use npyz::WriterBuilder;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dexrig-dexycb-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write_npz(path: &Path, arrays: &[(&str, Vec<u64>, Vec<f64>)]) {
        let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
        for (name, shape, data) in arrays {
            let mut w = npz
                .array::<f64>(name, Default::default())
                .unwrap()
                .default_dtype()
                .shape(shape)
                .begin_nd()
                .unwrap();
            w.extend(data.iter().copied()).unwrap();
            w.finish().unwrap();
        }
    }

    fn meta(frames: u32) -> SequenceMeta {
        SequenceMeta {
            serials: vec!["s1".into()],
            num_frames: frames,
            ycb_ids: vec![2, 5],
            ycb_grasp_ind: Some(0),
            mano_sides: vec!["right".into()],
            mano_calib: vec!["subject".into()],
            extrinsics: "x".into(),
        }
    }

    /// 3 frames × 2 objects of `[qx qy qz qw tx ty tz]`, all valid; `pose_m` all valid.
    fn pose_y_7() -> Vec<f64> {
        let mut v = Vec::new();
        for f in 0..3 {
            for o in 0..2 {
                v.extend([
                    0.0,
                    0.0,
                    0.6,
                    0.8,
                    0.1 * f64::from(f),
                    0.05 * f64::from(o),
                    0.6,
                ]);
            }
        }
        v
    }

    fn pose_y_34() -> Vec<f64> {
        let mut v = Vec::new();
        for f in 0..3 {
            for _ in 0..2 {
                v.extend([
                    0.0,
                    -1.0,
                    0.0,
                    0.1 * f64::from(f),
                    1.0,
                    0.0,
                    0.0,
                    0.2,
                    0.0,
                    0.0,
                    1.0,
                    0.3,
                ]);
            }
        }
        v
    }

    fn pose_m() -> Vec<f64> {
        (0..3 * 51).map(|i| f64::from(i % 51) * 0.01).collect()
    }

    fn load(
        dir: &Path,
        y: Vec<f64>,
        y_shape: Vec<u64>,
        m: Vec<f64>,
    ) -> Result<SequencePoses, String> {
        let p = dir.join("pose.npz");
        write_npz(&p, &[("pose_y", y_shape, y), ("pose_m", vec![3, 1, 51], m)]);
        load_poses(&p, &meta(3)).map_err(|e| e.to_string())
    }

    /// NaN, ∞, a quaternion that is not of unit norm, a 3x4 whose 3x3 part is 2·I or a
    /// reflection, and a translation of 1e300 m: refused at load, naming the file, the array,
    /// the frame and the field (NaN was imported as JSON null before, and fit/eval failed on
    /// it later).
    #[test]
    fn bad_pose_values_are_refused_naming_file_array_frame_and_field() {
        let dir = temp_dir("poses");
        let ok = load(&dir, pose_y_7(), vec![3, 2, 7], pose_m()).unwrap();
        assert_eq!(ok.objects.len(), 3);
        let ok = load(&dir, pose_y_34(), vec![3, 2, 3, 4], pose_m()).unwrap();
        assert!((ok.all_objects[2][1][4] - 0.2).abs() < 1e-12);
        // An all-zero row is "no pose".
        let mut y = pose_y_7();
        y[7..14].fill(0.0);
        let ok = load(&dir, y, vec![3, 2, 7], pose_m()).unwrap();
        assert_eq!(ok.all_objects[0][1], NO_POSE);
        let set7 = |i: usize, v: f64| {
            let mut y = pose_y_7();
            y[i] = v;
            y
        };
        let set34 = |i: usize, v: f64| {
            let mut y = pose_y_34();
            y[i] = v;
            y
        };
        let two_i = {
            let mut y = pose_y_34();
            for k in [12 * 3, 12 * 3 + 5, 12 * 3 + 10] {
                y[k] = 2.0;
            }
            y[12 * 3 + 1] = 0.0;
            y[12 * 3 + 4] = 0.0;
            y
        };
        let reflect = set34(12 * 5 + 10, -1.0);
        let cases: Vec<(Vec<f64>, Vec<u64>, &str, &str)> = vec![
            (
                set7(7 * 3 + 3, f64::NAN),
                vec![3, 2, 7],
                "frame 1, object 1",
                "'qw'",
            ),
            (
                set7(7 * 4 + 4, f64::INFINITY),
                vec![3, 2, 7],
                "frame 2, object 0",
                "'tx'",
            ),
            (set7(3, 2.0), vec![3, 2, 7], "frame 0, object 0", "norm"),
            (
                set7(7 * 5 + 6, 1e300),
                vec![3, 2, 7],
                "frame 2, object 1",
                "MAX_TRANSLATION_M",
            ),
            (
                set34(7, f64::NAN),
                vec![3, 2, 3, 4],
                "frame 0, object 0",
                "'t[1]'",
            ),
            (
                two_i,
                vec![3, 2, 3, 4],
                "frame 1, object 1",
                "not a rotation",
            ),
            (
                reflect,
                vec![3, 2, 3, 4],
                "frame 2, object 1",
                "determinant",
            ),
            (
                set34(12 + 11, -1e300),
                vec![3, 2, 3, 4],
                "frame 0, object 1",
                "MAX_TRANSLATION_M",
            ),
        ];
        for (y, shape, at, field) in cases {
            let e = load(&dir, y, shape, pose_m()).unwrap_err();
            assert!(
                e.contains("pose.npz")
                    && e.contains("'pose_y'")
                    && e.contains(at)
                    && e.contains(field),
                "{at} {field}: {e}"
            );
        }
        let mut m = pose_m();
        m[51 + 50] = f64::NAN;
        let e = load(&dir, pose_y_7(), vec![3, 2, 7], m).unwrap_err();
        assert!(
            e.contains("pose.npz")
                && e.contains("'pose_m'")
                && e.contains("frame 1")
                && e.contains("value 50"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A labels npz whose `joint_3d` holds NaN or 1e300: refused, naming the file, the
    /// keypoint and the coordinate; −1 (unannotated) is still no hand.
    #[test]
    fn bad_keypoints_are_refused_naming_file_and_keypoint() {
        let dir = temp_dir("labels");
        let p = dir.join("labels_000004.npz");
        let pose = dexrig_fit::math::Pose::identity();
        let kp: Vec<f64> = (0..63).map(|i| 0.01 * f64::from(i)).collect();
        write_npz(&p, &[("joint_3d", vec![1, 21, 3], kp.clone())]);
        assert!(frame_keypoints(&p, &pose).unwrap().is_some());
        write_npz(&p, &[("joint_3d", vec![1, 21, 3], vec![-1.0; 63])]);
        assert!(frame_keypoints(&p, &pose).unwrap().is_none());
        for (v, needle) in [
            (f64::NAN, "keypoint 5, coordinate z"),
            (1e300, "keypoint 5, coordinate z"),
        ] {
            let mut bad = kp.clone();
            bad[17] = v;
            write_npz(&p, &[("joint_3d", vec![1, 21, 3], bad)]);
            let e = frame_keypoints(&p, &pose).unwrap_err().to_string();
            assert!(
                e.contains("labels_000004.npz") && e.contains("joint_3d") && e.contains(needle),
                "{e}"
            );
        }
        assert!(frame_keypoints(&dir.join("labels_000009.npz"), &pose)
            .unwrap()
            .is_none());
        std::fs::remove_dir_all(&dir).ok();
    }

    /// meta.yml, a depth PNG, pose.npz and a labels npz that are a FIFO, /dev/zero or a
    /// directory: refused at once naming the file (meta.yml → /dev/zero grew to gigabytes in
    /// import-dexycb, and a FIFO blocked for ever); an npz over the cap is refused by its
    /// size before the zip reader sees it.
    #[test]
    fn non_regular_and_oversized_files_are_refused() {
        let dir = temp_dir("files");
        let fifo = dir.join("x.fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        let pose = dexrig_fit::math::Pose::identity();
        for (p, needle) in [
            (fifo.clone(), "a FIFO"),
            (PathBuf::from("/dev/zero"), "a character device"),
            (dir.clone(), "a directory"),
        ] {
            let name = p.display().to_string();
            let check = |e: String| {
                assert!(e.contains(&name) && e.contains(needle), "{e}");
            };
            check(load_meta(&p).unwrap_err().to_string());
            let mut out = vec![0u16; 640 * 480];
            check(
                read_depth_png(&p, 640, 480, &mut out, &mut Vec::new())
                    .unwrap_err()
                    .to_string(),
            );
            check(load_poses(&p, &meta(3)).unwrap_err().to_string());
            check(frame_keypoints(&p, &pose).unwrap_err().to_string());
        }
        let big = dir.join("big.npz");
        let f = std::fs::File::create(&big).unwrap();
        f.set_len(MAX_NPZ_FILE_BYTES + 1).unwrap();
        let e = load_poses(&big, &meta(3)).unwrap_err().to_string();
        assert!(
            e.contains("big.npz") && e.contains("MAX_NPZ_FILE_BYTES"),
            "{e}"
        );
        let e = frame_keypoints(&big, &pose).unwrap_err().to_string();
        assert!(
            e.contains("big.npz") && e.contains("MAX_NPZ_FILE_BYTES"),
            "{e}"
        );
        let big = dir.join("meta.yml");
        let f = std::fs::File::create(&big).unwrap();
        f.set_len(MAX_YAML_BYTES as u64 + 1).unwrap();
        let e = load_meta(&big).unwrap_err().to_string();
        assert!(
            e.contains("meta.yml") && e.contains("MAX_YAML_BYTES"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
