//! Reading and writing the BOP (Benchmark for 6D Object Pose) file formats
//! used by `dexrig refine`:
//!
//! * results CSV files (`scene_id,im_id,obj_id,score,R,t,time`),
//! * per-scene camera files (`scene_camera.json`),
//! * 16-bit greyscale depth images (`depth/{im_id:06}.png`).
//!
//! Units follow BOP: rotations are row-major 3x3 matrices mapping model
//! coordinates to camera coordinates, translations are in millimetres,
//! run times in seconds, intrinsics in pixels, and a depth pixel's value in
//! millimetres is `raw_value * depth_scale`.
//!
//! Everything read from outside is validated; malformed input produces a
//! [`BopError`] naming the file and, where it applies, the line, image id,
//! field or key. Nothing in this module panics on file data.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::{BufWriter, Cursor, Write};
use std::path::{Path, PathBuf};

/// Largest depth image accepted by [`decode_depth_png`], in pixels
/// (width * height). 16 777 216 = 4096 x 4096, i.e. at most 32 MiB of samples.
pub const MAX_DEPTH_PIXELS: u64 = 16_777_216;

/// Largest results CSV file [`read_estimates`] reads: 64 MiB. A BOP results file for a whole
/// core dataset is a few MB (about 150 bytes a row); parsed rows take about 4 times a
/// minimal row's bytes, so the cap bounds memory at a few hundred MB.
pub const MAX_RESULTS_CSV_BYTES: u64 = 64 << 20;

/// Largest `scene_camera.json` [`read_scene_camera`] reads: 16 MiB (BOP's are under 1 MB for
/// a thousand images; a parsed JSON value takes up to about 12 times its text).
pub const MAX_SCENE_CAMERA_BYTES: u64 = 16 << 20;

/// Largest `scene_gt.json` or targets file [`read_scene_gt_targets`] and [`read_targets`]
/// read: 64 MiB.
pub const MAX_TARGETS_BYTES: u64 = 64 << 20;

/// Largest depth PNG file [`read_depth_png`] reads: 64 MiB (an uncompressed PNG of
/// [`MAX_DEPTH_PIXELS`] 16-bit pixels is 32 MiB and a bit).
pub const MAX_DEPTH_PNG_BYTES: u64 = 64 << 20;

/// Malformed rows of a results CSV listed one by one in [`ParsedEstimates::errors`]; past
/// this, one last error counts the rest (so a file of garbage lines cannot make a list of
/// errors many times its size).
pub const MAX_LISTED_ROW_ERRORS: usize = 1000;

/// Tolerance of the rotation check on `R` in results files: every entry of
/// `R Rᵀ - I` and `det(R) - 1` must be within this (dimensionless) bound.
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// Column names of a BOP results CSV file, in order.
pub const RESULTS_HEADER: [&str; 7] = ["scene_id", "im_id", "obj_id", "score", "R", "t", "time"];

/// Errors from reading or writing BOP files.
#[derive(Debug, thiserror::Error)]
pub enum BopError {
    /// A file could not be read or written.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file (or a placeholder such as `<output>` for writers).
        path: PathBuf,
        /// The underlying I/O error (in the message only, not also a `source()`, so `{:#}`
        /// prints it once).
        cause: std::io::Error,
    },
    /// An input that is not a regular file (a FIFO, device or directory: refused without
    /// blocking), or that cannot be opened ([`dexrig_files`]'s rule; the message names the
    /// file, and there is no `source()`).
    #[error(transparent)]
    File(dexrig_files::FileError),
    /// One field of a results CSV row is malformed.
    #[error("{file}:{line}: field '{field}': {message}")]
    Field {
        /// Name of the file, as given by the caller.
        file: String,
        /// 1-based line number.
        line: usize,
        /// The column name (`scene_id`, `im_id`, `obj_id`, `score`, `R`, `t` or `time`).
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A results CSV row (or header) is malformed as a whole, e.g. has the
    /// wrong number of fields.
    #[error("{file}:{line}: {message}")]
    Row {
        /// Name of the file, as given by the caller.
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A `scene_camera.json` file is malformed.
    #[error("{file}: {}{message}", scene_camera_context(.im_id.as_deref(), .key.as_deref()))]
    SceneCamera {
        /// Name of the file, as given by the caller.
        file: String,
        /// The image id (the JSON key) of the offending entry, if any.
        im_id: Option<String>,
        /// The offending key inside the entry (e.g. `cam_K`), if any.
        key: Option<String>,
        /// What is wrong.
        message: String,
    },
    /// A `scene_gt.json` or targets file is malformed.
    #[error("{file}: {message}")]
    Targets {
        /// Name of the file.
        file: String,
        /// What is wrong (the entry and key named).
        message: String,
    },
    /// A depth PNG is malformed, of an unsupported kind, or cannot be encoded.
    #[error("{file}: {message}")]
    Png {
        /// Name of the file, as given by the caller (`<output>` for writers).
        file: String,
        /// What is wrong.
        message: String,
    },
}

fn scene_camera_context(im_id: Option<&str>, key: Option<&str>) -> String {
    let mut s = String::new();
    if let Some(id) = im_id {
        let _ = write!(s, "image '{id}': ");
    }
    if let Some(k) = key {
        let _ = write!(s, "key '{k}': ");
    }
    s
}

// ---------------------------------------------------------------------------
// Results CSV
// ---------------------------------------------------------------------------

/// One pose estimate: one row of a BOP results CSV file.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// BOP scene id.
    pub scene_id: u32,
    /// BOP image id within the scene.
    pub im_id: u32,
    /// BOP object id.
    pub obj_id: u32,
    /// Confidence score (dimensionless; higher is better).
    pub score: f64,
    /// Rotation, row-major 3x3, mapping model coordinates to camera coordinates.
    pub r: [f64; 9],
    /// Translation of the model origin in camera coordinates, in millimetres.
    pub t_mm: [f64; 3],
    /// Run time for the image, in seconds; `-1` when unknown.
    pub time_s: f64,
    /// 1-based line number in the source file; 0 if not read from a file.
    pub line: usize,
}

impl Estimate {
    /// The rotation `R` (model → camera) as a matrix.
    pub fn rotation_matrix(&self) -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::from_row_slice(&self.r)
    }

    /// The translation `t` in millimetres as a vector.
    pub fn translation_mm(&self) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::from(self.t_mm)
    }
}

/// The result of parsing a results CSV file: every well-formed row, plus
/// one error for each malformed row (a malformed row never stops the others).
#[derive(Debug, Default)]
pub struct ParsedEstimates {
    /// Well-formed rows, in file order.
    pub estimates: Vec<Estimate>,
    /// One error per malformed row (or header), in file order.
    pub errors: Vec<BopError>,
}

/// Parses the text of a BOP results CSV file.
///
/// The header line is optional (it is recognised when the first non-empty
/// line starts with `scene_id`; its columns must then be exactly
/// [`RESULTS_HEADER`]). Blank lines are skipped. Each row must have exactly
/// 7 comma-separated fields; ids are non-negative integers, `score` and
/// `time` (seconds, may be negative) finite numbers, `R` 9 space-separated
/// finite numbers forming a rotation (see [`ROTATION_TOLERANCE`]) and `t`
/// 3 space-separated finite numbers in millimetres.
///
/// `file_name` is only used in error messages.
pub fn parse_estimates(text: &str, file_name: &str) -> ParsedEstimates {
    let mut out = ParsedEstimates::default();
    let mut seen_content = false;
    // Malformed rows past MAX_LISTED_ROW_ERRORS: (count, first line).
    let mut unlisted: (usize, usize) = (0, 0);
    let mut push_error = |errors: &mut Vec<BopError>, e: BopError, line_no: usize| {
        if errors.len() < MAX_LISTED_ROW_ERRORS {
            errors.push(e);
        } else {
            if unlisted.0 == 0 {
                unlisted.1 = line_no;
            }
            unlisted.0 += 1;
        }
    };
    for (idx, raw) in text.lines().enumerate() {
        let line_no = idx + 1;
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        let first = !seen_content;
        seen_content = true;
        if first && line.starts_with("scene_id") {
            let cols: Vec<&str> = line.split(',').map(str::trim).collect();
            if cols != RESULTS_HEADER {
                out.errors.push(BopError::Row {
                    file: file_name.to_string(),
                    line: line_no,
                    message: format!(
                        "header must be '{}', found '{}'",
                        RESULTS_HEADER.join(","),
                        line
                    ),
                });
            }
            continue;
        }
        match parse_row(line, file_name, line_no) {
            Ok(e) => out.estimates.push(e),
            Err(e) => push_error(&mut out.errors, e, line_no),
        }
    }
    if unlisted.0 > 0 {
        out.errors.push(BopError::Row {
            file: file_name.to_string(),
            line: unlisted.1,
            message: format!(
                "{} more malformed rows from this line on are not listed (only the first \
                 {MAX_LISTED_ROW_ERRORS} are)",
                unlisted.0
            ),
        });
    }
    out
}

/// Reads at most `cap` bytes of `path` (`what` names it) as UTF-8 text, through the one
/// file-reading rule: a regular file only (a FIFO, device or directory is [`BopError::File`],
/// refused without blocking); a larger file (by its size, or by what it yields while read) is
/// [`BopError::Io`] with [`std::io::ErrorKind::InvalidData`] naming the cap.
fn read_text_capped(path: &Path, cap: u64, cap_name: &str, what: &str) -> Result<String, BopError> {
    let bytes = read_capped(path, cap, cap_name, what)?;
    String::from_utf8(bytes).map_err(|_| BopError::Io {
        path: path.to_path_buf(),
        cause: std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "stream did not contain valid UTF-8",
        ),
    })
}

/// Reads at most `cap` bytes of `path` (see [`read_text_capped`]).
fn read_capped(path: &Path, cap: u64, cap_name: &str, what: &str) -> Result<Vec<u8>, BopError> {
    use std::io::Read;
    let io = |cause| BopError::Io {
        path: path.to_path_buf(),
        cause,
    };
    let too_big = |len: u64| {
        io(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{len} bytes, more than the {cap}-byte cap ({cap_name})"),
        ))
    };
    let file = dexrig_files::open_regular(path, what).map_err(|e| match e {
        dexrig_files::FileError::Io { cause, .. } => io(cause),
        other => BopError::File(other),
    })?;
    let len = file.metadata().map_err(io)?.len();
    if len > cap {
        return Err(too_big(len));
    }
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    file.take(cap.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io)?;
    let got = u64::try_from(bytes.len()).unwrap_or(u64::MAX);
    if got > cap {
        return Err(too_big(got));
    }
    Ok(bytes)
}

/// Reads and parses a BOP results CSV file (see [`parse_estimates`]).
///
/// Returns [`BopError::Io`] if the file cannot be read (or is not UTF-8, or is
/// over [`MAX_RESULTS_CSV_BYTES`]); per-row problems are reported in [`ParsedEstimates::errors`].
pub fn read_estimates(path: &Path) -> Result<ParsedEstimates, BopError> {
    let text = read_text_capped(
        path,
        MAX_RESULTS_CSV_BYTES,
        "MAX_RESULTS_CSV_BYTES",
        "the BOP results CSV",
    )?;
    Ok(parse_estimates(&text, &path.display().to_string()))
}

/// Writes a BOP results CSV file: the header line, then one line per row.
///
/// Numbers are written with Rust's `{}` formatting for `f64`, which
/// round-trips exactly through [`parse_estimates`]. The `line` field is not
/// written. Returns an [`std::io::ErrorKind::InvalidInput`] error (before
/// writing anything) if any number is NaN or infinite, since such a file
/// could not be read back.
pub fn write_estimates<W: Write>(out: W, rows: &[Estimate]) -> std::io::Result<()> {
    for row in rows {
        let all = [row.score, row.time_s]
            .iter()
            .chain(row.r.iter())
            .chain(row.t_mm.iter())
            .all(|v| v.is_finite());
        if !all {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "estimate scene {} image {} object {} has a non-finite number",
                    row.scene_id, row.im_id, row.obj_id
                ),
            ));
        }
    }
    let mut w = BufWriter::new(out);
    writeln!(w, "{}", RESULTS_HEADER.join(","))?;
    for row in rows {
        let r = join_numbers(&row.r);
        let t = join_numbers(&row.t_mm);
        writeln!(
            w,
            "{},{},{},{},{},{},{}",
            row.scene_id, row.im_id, row.obj_id, row.score, r, t, row.time_s
        )?;
    }
    w.flush()
}

fn join_numbers(values: &[f64]) -> String {
    let mut s = String::new();
    for (i, v) in values.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        let _ = write!(s, "{v}");
    }
    s
}

fn parse_row(line: &str, file: &str, line_no: usize) -> Result<Estimate, BopError> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    let [scene, im, obj, score, r, t, time] = fields.as_slice() else {
        return Err(BopError::Row {
            file: file.to_string(),
            line: line_no,
            message: format!(
                "expected {} comma-separated fields ({}), found {}",
                RESULTS_HEADER.len(),
                RESULTS_HEADER.join(","),
                fields.len()
            ),
        });
    };
    let field_err = |field: &str, message: String| BopError::Field {
        file: file.to_string(),
        line: line_no,
        field: field.to_string(),
        message,
    };
    let scene_id = parse_id(scene).map_err(|m| field_err("scene_id", m))?;
    let im_id = parse_id(im).map_err(|m| field_err("im_id", m))?;
    let obj_id = parse_id(obj).map_err(|m| field_err("obj_id", m))?;
    let score = parse_finite(score).map_err(|m| field_err("score", m))?;
    let r: [f64; 9] = parse_vector(r).map_err(|m| field_err("R", m))?;
    check_rotation(&r).map_err(|m| field_err("R", m))?;
    let t_mm: [f64; 3] = parse_vector(t).map_err(|m| field_err("t", m))?;
    let time_s = parse_finite(time).map_err(|m| field_err("time", m))?;
    Ok(Estimate {
        scene_id,
        im_id,
        obj_id,
        score,
        r,
        t_mm,
        time_s,
        line: line_no,
    })
}

fn parse_id(s: &str) -> Result<u32, String> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return Err(format!("expected a non-negative integer, found '{s}'"));
    }
    s.parse::<u32>()
        .map_err(|_| format!("integer '{s}' is out of range (at most {})", u32::MAX))
}

fn parse_finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("expected a number, found '{s}'"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("expected a finite number, found '{s}'"))
    }
}

fn parse_vector<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let parts: Vec<&str> = s.split_whitespace().collect();
    if parts.len() != N {
        return Err(format!(
            "expected {N} space-separated values, found {}",
            parts.len()
        ));
    }
    let mut out = [0.0; N];
    for (i, (slot, part)) in out.iter_mut().zip(parts.iter()).enumerate() {
        *slot = parse_finite(part).map_err(|m| format!("value {}: {m}", i + 1))?;
    }
    Ok(out)
}

fn check_rotation(r: &[f64; 9]) -> Result<(), String> {
    let m = nalgebra::Matrix3::from_row_slice(r);
    let err = (m * m.transpose() - nalgebra::Matrix3::identity()).amax();
    if err.is_nan() || err > ROTATION_TOLERANCE {
        return Err(format!(
            "not a rotation matrix: R Rᵀ differs from the identity by {err:.3e} \
             (tolerance {ROTATION_TOLERANCE:e})"
        ));
    }
    let det = m.determinant();
    if det.is_nan() || (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(format!(
            "not a rotation matrix: determinant is {det}, expected 1 \
             (tolerance {ROTATION_TOLERANCE:e})"
        ));
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// scene_camera.json
// ---------------------------------------------------------------------------

/// Pinhole intrinsics and depth scale of one image, from `scene_camera.json`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneCamera {
    /// Focal length along x, in pixels (`cam_K[0]`).
    pub fx: f64,
    /// Focal length along y, in pixels (`cam_K[4]`).
    pub fy: f64,
    /// Principal point x, in pixels (`cam_K[2]`).
    pub cx: f64,
    /// Principal point y, in pixels (`cam_K[5]`).
    pub cy: f64,
    /// Millimetres per raw depth unit: depth in mm = raw PNG value * this.
    pub depth_scale_mm: f64,
}

/// Path of a scene's camera file: `scene_dir/scene_camera.json`.
pub fn scene_camera_path(scene_dir: &Path) -> PathBuf {
    scene_dir.join("scene_camera.json")
}

/// Reads and parses a `scene_camera.json` file (see [`parse_scene_camera`]).
///
/// Returns [`BopError::Io`] if the file cannot be read (or is over [`MAX_SCENE_CAMERA_BYTES`]).
pub fn read_scene_camera(path: &Path) -> Result<BTreeMap<u32, SceneCamera>, BopError> {
    let text = read_text_capped(
        path,
        MAX_SCENE_CAMERA_BYTES,
        "MAX_SCENE_CAMERA_BYTES",
        "scene_camera.json",
    )?;
    parse_scene_camera(&text, &path.display().to_string())
}

/// Parses the text of a BOP `scene_camera.json` file: a JSON object keyed by
/// image id (a decimal integer string) whose values hold `cam_K` (9 numbers,
/// row-major, pixels) and `depth_scale` (mm per raw depth unit). Other keys
/// (`cam_R_w2c`, `cam_t_w2c`, `elev`, `mode`, ...) are ignored.
///
/// `cam_K` must be `[fx, 0, cx, 0, fy, cy, 0, 0, 1]` with `fx, fy > 0`
/// (skew and a non-standard last row are rejected, since [`SceneCamera`]
/// cannot represent them); `depth_scale` must be finite and positive.
/// `file_name` is only used in error messages.
pub fn parse_scene_camera(
    text: &str,
    file_name: &str,
) -> Result<BTreeMap<u32, SceneCamera>, BopError> {
    let err = |im_id: Option<&str>, key: Option<&str>, message: String| BopError::SceneCamera {
        file: file_name.to_string(),
        im_id: im_id.map(str::to_string),
        key: key.map(str::to_string),
        message,
    };
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| err(None, None, format!("invalid JSON: {e}")))?;
    let obj = value.as_object().ok_or_else(|| {
        err(
            None,
            None,
            format!(
                "expected a JSON object keyed by image id, found {}",
                json_kind(&value)
            ),
        )
    })?;
    let mut cams = BTreeMap::new();
    for (id_str, entry) in obj {
        let id = parse_id(id_str).map_err(|m| err(Some(id_str), None, format!("image id: {m}")))?;
        let entry_obj = entry.as_object().ok_or_else(|| {
            err(
                Some(id_str),
                None,
                format!("expected a JSON object, found {}", json_kind(entry)),
            )
        })?;
        let k_val = entry_obj
            .get("cam_K")
            .ok_or_else(|| err(Some(id_str), Some("cam_K"), "missing".to_string()))?;
        let k_err = |m: String| err(Some(id_str), Some("cam_K"), m);
        let k_arr = k_val.as_array().ok_or_else(|| {
            k_err(format!(
                "expected an array of 9 numbers, found {}",
                json_kind(k_val)
            ))
        })?;
        if k_arr.len() != 9 {
            return Err(k_err(format!(
                "expected 9 numbers, found {} values",
                k_arr.len()
            )));
        }
        let mut k = [0.0f64; 9];
        for (i, (slot, v)) in k.iter_mut().zip(k_arr.iter()).enumerate() {
            *slot = v
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| k_err(format!("value {}: expected a number, found {}", i + 1, v)))?;
        }
        let [fx, skew, cx, k3, fy, cy, k6, k7, k8] = k;
        if fx <= 0.0 || fy <= 0.0 {
            return Err(k_err(format!(
                "focal lengths must be positive, found fx = {fx}, fy = {fy}"
            )));
        }
        if skew != 0.0 || k3 != 0.0 {
            return Err(k_err(format!(
                "skew is not supported: expected cam_K[1] = cam_K[3] = 0, found {skew}, {k3}"
            )));
        }
        if k6 != 0.0 || k7 != 0.0 || k8 != 1.0 {
            return Err(k_err(format!(
                "last row must be [0, 0, 1], found [{k6}, {k7}, {k8}]"
            )));
        }
        let ds_val = entry_obj
            .get("depth_scale")
            .ok_or_else(|| err(Some(id_str), Some("depth_scale"), "missing".to_string()))?;
        let depth_scale_mm = ds_val.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
            err(
                Some(id_str),
                Some("depth_scale"),
                format!("expected a number, found {ds_val}"),
            )
        })?;
        if depth_scale_mm <= 0.0 {
            return Err(err(
                Some(id_str),
                Some("depth_scale"),
                format!("must be positive, found {depth_scale_mm}"),
            ));
        }
        let cam = SceneCamera {
            fx,
            fy,
            cx,
            cy,
            depth_scale_mm,
        };
        if cams.insert(id, cam).is_some() {
            return Err(err(
                Some(id_str),
                None,
                format!("image id {id} appears more than once"),
            ));
        }
    }
    Ok(cams)
}

/// Writes a `scene_camera.json` file with, for each image id, `cam_K` as
/// `[fx, 0, cx, 0, fy, cy, 0, 0, 1]` (pixels) and `depth_scale` (mm per raw
/// depth unit). Keys are written in increasing numeric order.
///
/// Returns an [`std::io::ErrorKind::InvalidInput`] error (before writing
/// anything) if any number is NaN or infinite.
pub fn write_scene_camera<W: Write>(
    out: W,
    cams: &BTreeMap<u32, SceneCamera>,
) -> std::io::Result<()> {
    for (id, c) in cams {
        if ![c.fx, c.fy, c.cx, c.cy, c.depth_scale_mm]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("camera of image {id} has a non-finite number"),
            ));
        }
    }
    let mut w = BufWriter::new(out);
    write!(w, "{{")?;
    for (i, (id, c)) in cams.iter().enumerate() {
        if i > 0 {
            write!(w, ",")?;
        }
        // `{:?}` of a finite f64 is valid JSON ("1.0", "1e-7") and round-trips.
        write!(
            w,
            "\n  \"{id}\": {{\"cam_K\": [{:?}, 0.0, {:?}, 0.0, {:?}, {:?}, 0.0, 0.0, 1.0], \
             \"depth_scale\": {:?}}}",
            c.fx, c.cx, c.fy, c.cy, c.depth_scale_mm
        )?;
    }
    if !cams.is_empty() {
        writeln!(w)?;
    }
    writeln!(w, "}}")?;
    w.flush()
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

// ---------------------------------------------------------------------------
// Depth PNG
// ---------------------------------------------------------------------------

/// A raw BOP depth image: 16-bit values, row-major; multiply by
/// [`SceneCamera::depth_scale_mm`] for millimetres (0 means no measurement).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Raw depth values, row-major, `width * height` of them.
    pub data: Vec<u16>,
}

impl DepthImage {
    /// The raw value at column `x`, row `y` (pixels), or `None` outside the
    /// image (or if `data` is shorter than `width * height`).
    pub fn get(&self, x: u32, y: u32) -> Option<u16> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let idx = (y as usize)
            .checked_mul(self.width as usize)?
            .checked_add(x as usize)?;
        self.data.get(idx).copied()
    }
}

/// Path of an image's depth PNG: `scene_dir/depth/{im_id:06}.png`.
pub fn depth_png_path(scene_dir: &Path, im_id: u32) -> PathBuf {
    scene_dir.join("depth").join(format!("{im_id:06}.png"))
}

/// Reads and decodes a depth PNG (see [`decode_depth_png`]).
///
/// Returns [`BopError::Io`] if the file cannot be read (or is over [`MAX_DEPTH_PNG_BYTES`]).
pub fn read_depth_png(path: &Path) -> Result<DepthImage, BopError> {
    let bytes = read_capped(
        path,
        MAX_DEPTH_PNG_BYTES,
        "MAX_DEPTH_PNG_BYTES",
        "the depth PNG",
    )?;
    decode_depth_png(&bytes, &path.display().to_string())
}

/// Decodes a BOP depth PNG from memory. It must be a 16-bit single-channel
/// greyscale PNG of at most [`MAX_DEPTH_PIXELS`] pixels; anything else, and
/// any corrupt or truncated file, gives [`BopError::Png`] naming `file_name`.
pub fn decode_depth_png(bytes: &[u8], file_name: &str) -> Result<DepthImage, BopError> {
    let png_err = |message: String| BopError::Png {
        file: file_name.to_string(),
        message,
    };
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    let (width, height) = {
        let info = decoder
            .read_header_info()
            .map_err(|e| png_err(format!("cannot read PNG header: {e}")))?;
        if info.bit_depth != png::BitDepth::Sixteen || info.color_type != png::ColorType::Grayscale
        {
            return Err(png_err(format!(
                "expected a 16-bit greyscale depth PNG, found {}-bit {}",
                info.bit_depth as u8,
                color_type_name(info.color_type)
            )));
        }
        let pixels = u64::from(info.width) * u64::from(info.height);
        if pixels == 0 || pixels > MAX_DEPTH_PIXELS {
            return Err(png_err(format!(
                "image size {}x{} is outside the supported range (1 to {MAX_DEPTH_PIXELS} pixels)",
                info.width, info.height
            )));
        }
        (info.width, info.height)
    };
    let mut reader = decoder
        .read_info()
        .map_err(|e| png_err(format!("cannot read PNG: {e}")))?;
    // The header was checked above; check again what the reader will output.
    let (ct, bd) = reader.output_color_type();
    if ct != png::ColorType::Grayscale || bd != png::BitDepth::Sixteen {
        return Err(png_err(format!(
            "expected 16-bit greyscale output, decoder produces {}-bit {}",
            bd as u8,
            color_type_name(ct)
        )));
    }
    let n_pixels = (width as usize)
        .checked_mul(height as usize)
        .ok_or_else(|| png_err("image too large".to_string()))?;
    let n_bytes = n_pixels
        .checked_mul(2)
        .ok_or_else(|| png_err("image too large".to_string()))?;
    if reader.output_buffer_size() != Some(n_bytes) {
        return Err(png_err(format!(
            "unexpected decoded size {:?} bytes for {width}x{height} 16-bit pixels",
            reader.output_buffer_size()
        )));
    }
    let mut buf = vec![0u8; n_bytes];
    reader
        .next_frame(&mut buf)
        .map_err(|e| png_err(format!("cannot decode PNG image data: {e}")))?;
    let data = buf
        .chunks_exact(2)
        .map(|c| match c {
            [hi, lo] => u16::from_be_bytes([*hi, *lo]),
            _ => 0,
        })
        .collect();
    Ok(DepthImage {
        width,
        height,
        data,
    })
}

/// Encodes a depth image as a 16-bit greyscale PNG (the BOP depth format).
///
/// Fails with [`BopError::Png`] (file `<output>`) if the image is empty or
/// `data.len() != width * height`, and with [`BopError::Io`] if writing fails.
pub fn write_depth_png<W: Write>(out: W, img: &DepthImage) -> Result<(), BopError> {
    const OUT: &str = "<output>";
    let png_err = |message: String| BopError::Png {
        file: OUT.to_string(),
        message,
    };
    let expected = (img.width as usize).checked_mul(img.height as usize);
    if img.width == 0 || img.height == 0 || expected != Some(img.data.len()) {
        return Err(png_err(format!(
            "depth image is {}x{} but has {} values",
            img.width,
            img.height,
            img.data.len()
        )));
    }
    let enc_err = |e: png::EncodingError| match e {
        png::EncodingError::IoError(cause) => BopError::Io {
            path: PathBuf::from(OUT),
            cause,
        },
        other => png_err(format!("cannot encode PNG: {other}")),
    };
    let mut buffered = BufWriter::new(out);
    let mut encoder = png::Encoder::new(&mut buffered, img.width, img.height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Sixteen);
    let mut writer = encoder.write_header().map_err(enc_err)?;
    let bytes: Vec<u8> = img.data.iter().flat_map(|v| v.to_be_bytes()).collect();
    writer.write_image_data(&bytes).map_err(enc_err)?;
    writer.finish().map_err(enc_err)?;
    buffered.flush().map_err(|cause| BopError::Io {
        path: PathBuf::from(OUT),
        cause,
    })
}

fn color_type_name(ct: png::ColorType) -> &'static str {
    match ct {
        png::ColorType::Grayscale => "greyscale",
        png::ColorType::Rgb => "RGB",
        png::ColorType::Indexed => "indexed (palette)",
        png::ColorType::GrayscaleAlpha => "greyscale+alpha",
        png::ColorType::Rgba => "RGBA",
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    const ID: &str = "1 0 0 0 1 0 0 0 1";

    fn sample_estimates() -> Vec<Estimate> {
        let (s, c) = (0.3f64.sin(), 0.3f64.cos());
        vec![
            Estimate {
                scene_id: 48,
                im_id: 1,
                obj_id: 5,
                score: 0.875,
                r: [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0],
                t_mm: [12.345678901234567, -40.1, 812.000001],
                time_s: 0.1234,
                line: 0,
            },
            Estimate {
                scene_id: 0,
                im_id: 4294967295,
                obj_id: 21,
                score: -1.5e-7,
                r: [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0],
                t_mm: [0.0, -0.0, 1e-300],
                time_s: -1.0,
                line: 0,
            },
        ]
    }

    fn field_error(e: &BopError) -> (&str, usize, &str, &str) {
        match e {
            BopError::Field {
                file,
                line,
                field,
                message,
            } => (file, *line, field, message),
            other => panic!("expected a Field error, got {other:?}"),
        }
    }

    /// Parses `rows` (after a header at line 1) and returns the single error.
    fn single_error(row: &str) -> BopError {
        let text = format!("scene_id,im_id,obj_id,score,R,t,time\n{row}\n");
        let mut parsed = parse_estimates(&text, "in.csv");
        assert!(parsed.estimates.is_empty(), "{:?}", parsed.estimates);
        assert_eq!(parsed.errors.len(), 1, "{:?}", parsed.errors);
        parsed.errors.pop().unwrap()
    }

    #[test]
    fn estimates_round_trip() {
        let rows = sample_estimates();
        let mut buf = Vec::new();
        write_estimates(&mut buf, &rows).unwrap();
        let text = String::from_utf8(buf).unwrap();
        assert!(text.starts_with("scene_id,im_id,obj_id,score,R,t,time\n"));
        let parsed = parse_estimates(&text, "out.csv");
        assert!(parsed.errors.is_empty(), "{:?}", parsed.errors);
        assert_eq!(parsed.estimates.len(), rows.len());
        for (i, (got, want)) in parsed.estimates.iter().zip(&rows).enumerate() {
            assert_eq!(got.line, i + 2);
            let got = Estimate {
                line: 0,
                ..got.clone()
            };
            assert_eq!(&got, want);
            // Bit-exact, including the sign of zero.
            for (a, b) in got.t_mm.iter().zip(want.t_mm.iter()) {
                assert_eq!(a.to_bits(), b.to_bits());
            }
        }
    }

    #[test]
    fn estimates_round_trip_through_file() {
        let dir = std::env::temp_dir().join(format!("bop_io_test_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("est.csv");
        write_estimates(std::fs::File::create(&path).unwrap(), &sample_estimates()).unwrap();
        let parsed = read_estimates(&path).unwrap();
        assert!(parsed.errors.is_empty());
        assert_eq!(parsed.estimates.len(), 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn write_estimates_rejects_non_finite() {
        let mut rows = sample_estimates();
        rows[1].t_mm[2] = f64::NAN;
        let mut buf = Vec::new();
        let err = write_estimates(&mut buf, &rows).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
        assert!(buf.is_empty());
    }

    #[test]
    fn header_is_optional_and_blank_lines_skipped() {
        let text = format!("\n\n1,2,3,0.5,{ID},1 2 3,-1\r\n\n4,5,6,1,{ID}, 4 5 6 ,0.25\n");
        let parsed = parse_estimates(&text, "nohdr.csv");
        assert!(parsed.errors.is_empty(), "{:?}", parsed.errors);
        assert_eq!(parsed.estimates.len(), 2);
        let a = &parsed.estimates[0];
        assert_eq!((a.scene_id, a.im_id, a.obj_id, a.line), (1, 2, 3, 3));
        assert_eq!(a.t_mm, [1.0, 2.0, 3.0]);
        assert_eq!(a.time_s, -1.0);
        let b = &parsed.estimates[1];
        assert_eq!((b.scene_id, b.line), (4, 5));
        assert_eq!(b.t_mm, [4.0, 5.0, 6.0]);
        assert_eq!(b.time_s, 0.25);
        assert_eq!(b.rotation_matrix(), nalgebra::Matrix3::identity());
        assert_eq!(b.translation_mm(), nalgebra::Vector3::new(4.0, 5.0, 6.0));
    }

    #[test]
    fn empty_text_gives_nothing() {
        let parsed = parse_estimates("", "e.csv");
        assert!(parsed.estimates.is_empty() && parsed.errors.is_empty());
        let parsed = parse_estimates("scene_id,im_id,obj_id,score,R,t,time\n", "e.csv");
        assert!(parsed.estimates.is_empty() && parsed.errors.is_empty());
    }

    #[test]
    fn wrong_header_is_reported() {
        let text = format!("scene_id,obj_id,im_id,score,R,t,time\n1,2,3,0.5,{ID},1 2 3,-1\n");
        let parsed = parse_estimates(&text, "h.csv");
        assert_eq!(parsed.estimates.len(), 1);
        assert_eq!(parsed.errors.len(), 1);
        assert!(
            matches!(&parsed.errors[0], BopError::Row { file, line: 1, .. } if file == "h.csv")
        );
    }

    #[test]
    fn wrong_field_count_is_row_error() {
        let e = single_error(&format!("1,2,3,0.5,{ID},1 2 3"));
        match &e {
            BopError::Row {
                file,
                line,
                message,
            } => {
                assert_eq!((file.as_str(), *line), ("in.csv", 2));
                assert!(message.contains("found 6"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        assert!(e.to_string().starts_with("in.csv:2: expected 7"), "{e}");
        let e = single_error(&format!("1,2,3,0.5,{ID},1 2 3,-1,extra"));
        assert!(e.to_string().contains("found 8"), "{e}");
    }

    #[test]
    fn bad_number_in_r() {
        let e = single_error("1,2,3,0.5,1 0 0 0 x 0 0 0 1,1 2 3,-1");
        let (file, line, field, message) = field_error(&e);
        assert_eq!((file, line, field), ("in.csv", 2, "R"));
        assert!(
            message.contains("value 5") && message.contains("'x'"),
            "{message}"
        );
    }

    #[test]
    fn eight_values_in_r() {
        let e = single_error("1,2,3,0.5,1 0 0 0 1 0 0 0,1 2 3,-1");
        assert_eq!(
            e.to_string(),
            "in.csv:2: field 'R': expected 9 space-separated values, found 8"
        );
    }

    #[test]
    fn non_rotation_r() {
        // Scaled identity: R Rᵀ = 4 I.
        let e = single_error("1,2,3,0.5,2 0 0 0 2 0 0 0 2,1 2 3,-1");
        let (_, line, field, message) = field_error(&e);
        assert_eq!((line, field), (2, "R"));
        assert!(message.contains("not a rotation"), "{message}");
        // Reflection: orthonormal but det = -1.
        let e = single_error("1,2,3,0.5,-1 0 0 0 1 0 0 0 1,1 2 3,-1");
        let (_, _, field, message) = field_error(&e);
        assert_eq!(field, "R");
        assert!(message.contains("determinant"), "{message}");
        // Rounded to 6 digits is still accepted.
        let text = "1,2,3,0.5,0.955336 -0.295520 0 0.295520 0.955336 0 0 0 1,1 2 3,-1";
        assert!(parse_estimates(text, "x").errors.is_empty());
    }

    #[test]
    fn nan_in_t() {
        let e = single_error(&format!("1,2,3,0.5,{ID},1 NaN 3,-1"));
        let (file, line, field, message) = field_error(&e);
        assert_eq!((file, line, field), ("in.csv", 2, "t"));
        assert!(message.contains("finite"), "{message}");
        let e = single_error(&format!("1,2,3,0.5,{ID},1 2,-1"));
        assert_eq!(field_error(&e).2, "t");
        let e = single_error(&format!("1,2,3,0.5,{ID},1 2 3,inf"));
        assert_eq!(field_error(&e).2, "time");
        let e = single_error(&format!("1,2,3,abc,{ID},1 2 3,-1"));
        assert_eq!(field_error(&e).2, "score");
    }

    #[test]
    fn bad_ids() {
        for (row, field) in [
            (format!("1,2,x3,0.5,{ID},1 2 3,-1"), "obj_id"),
            (format!("1,2,-3,0.5,{ID},1 2 3,-1"), "obj_id"),
            (format!("1,2,3.0,0.5,{ID},1 2 3,-1"), "obj_id"),
            (format!("1,2,,0.5,{ID},1 2 3,-1"), "obj_id"),
            (format!("1,4294967296,3,0.5,{ID},1 2 3,-1"), "im_id"),
            (format!("s,2,3,0.5,{ID},1 2 3,-1"), "scene_id"),
        ] {
            let e = single_error(&row);
            let (file, line, f, _) = field_error(&e);
            assert_eq!((file, line, f), ("in.csv", 2, field), "{row}: {e}");
            assert!(e
                .to_string()
                .starts_with(&format!("in.csv:2: field '{field}': ")));
        }
    }

    #[test]
    fn one_bad_row_among_good_rows() {
        let text = format!(
            "scene_id,im_id,obj_id,score,R,t,time\n\
             1,1,1,0.5,{ID},1 2 3,-1\n\
             1,2,1,0.5,{ID},1 2 3,-1\n\
             1,3,1,0.5,{ID},1 2,-1\n\
             1,4,1,0.5,{ID},1 2 3,-1\n"
        );
        let parsed = parse_estimates(&text, "mixed.csv");
        assert_eq!(parsed.estimates.len(), 3);
        let ids: Vec<u32> = parsed.estimates.iter().map(|e| e.im_id).collect();
        assert_eq!(ids, [1, 2, 4]);
        assert_eq!(parsed.errors.len(), 1);
        let (file, line, field, _) = field_error(&parsed.errors[0]);
        assert_eq!((file, line, field), ("mixed.csv", 4, "t"));
    }

    #[test]
    fn read_estimates_missing_file_is_io_error() {
        let err = read_estimates(Path::new("/nonexistent/dir/est.csv")).unwrap_err();
        assert!(matches!(err, BopError::Io { .. }), "{err:?}");
        assert!(err.to_string().contains("/nonexistent/dir/est.csv"));
    }

    // ----- scene_camera.json -----

    fn sample_cams() -> BTreeMap<u32, SceneCamera> {
        let mut cams = BTreeMap::new();
        cams.insert(
            0,
            SceneCamera {
                fx: 572.4114,
                fy: 573.57043,
                cx: 325.2611,
                cy: 242.04899,
                depth_scale_mm: 1.0,
            },
        );
        cams.insert(
            10,
            SceneCamera {
                fx: 1075.65091572,
                fy: 1073.90347929,
                cx: 320.0,
                cy: 240.0,
                depth_scale_mm: 0.1,
            },
        );
        cams.insert(
            2,
            SceneCamera {
                fx: 1e3,
                fy: 1e-3,
                cx: -5.5,
                cy: 1e16,
                depth_scale_mm: 0.09999999999999999,
            },
        );
        cams
    }

    /// Parses `text`, expecting a `SceneCamera` error; returns (im_id, key, Display).
    fn scene_error(text: &str) -> (Option<String>, Option<String>, String) {
        let e = parse_scene_camera(text, "scene_camera.json").unwrap_err();
        let display = e.to_string();
        match e {
            BopError::SceneCamera {
                file, im_id, key, ..
            } => {
                assert_eq!(file, "scene_camera.json");
                (im_id, key, display)
            }
            other => panic!("expected a SceneCamera error, got {other:?}"),
        }
    }

    /// serde_json without its `float_roundtrip` feature may parse a number
    /// 1 ulp away from the nearest f64, so compare within a relative 1e-15.
    fn assert_cams_close(a: &BTreeMap<u32, SceneCamera>, b: &BTreeMap<u32, SceneCamera>) {
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
        for (x, y) in a.values().zip(b.values()) {
            let xs = [x.fx, x.fy, x.cx, x.cy, x.depth_scale_mm];
            let ys = [y.fx, y.fy, y.cx, y.cy, y.depth_scale_mm];
            for (u, v) in xs.iter().zip(ys.iter()) {
                assert!(
                    (u - v).abs() <= 1e-15 * u.abs().max(v.abs()),
                    "{x:?} vs {y:?}"
                );
            }
        }
    }

    #[test]
    fn scene_camera_round_trip() {
        let cams = sample_cams();
        let mut buf = Vec::new();
        write_scene_camera(&mut buf, &cams).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let back = parse_scene_camera(&text, "sc.json").unwrap();
        assert_cams_close(&back, &cams);
        // Typical values (as found in BOP files) come back exactly.
        assert_eq!(back[&0], cams[&0]);
        assert_eq!(back[&10], cams[&10]);
        // Empty map round-trips too.
        let mut buf = Vec::new();
        write_scene_camera(&mut buf, &BTreeMap::new()).unwrap();
        let back = parse_scene_camera(std::str::from_utf8(&buf).unwrap(), "e.json").unwrap();
        assert!(back.is_empty());
    }

    #[test]
    fn scene_camera_real_bop_entry() {
        let text = r#"{
          "0": {"cam_K": [572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0],
                "cam_R_w2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_w2c": [0, 0, 0],
                "depth_scale": 1.0, "elev": 45, "mode": 0},
          "3": {"cam_K": [1, 0, 2, 0, 3, 4, 0, 0, 1], "depth_scale": 0.1}
        }"#;
        let cams = parse_scene_camera(text, "sc.json").unwrap();
        assert_eq!(cams.len(), 2);
        assert_eq!(cams[&0].fx, 572.4114);
        assert_eq!(cams[&0].cy, 242.04899);
        assert_eq!(
            cams[&3],
            SceneCamera {
                fx: 1.0,
                fy: 3.0,
                cx: 2.0,
                cy: 4.0,
                depth_scale_mm: 0.1
            }
        );
    }

    #[test]
    fn scene_camera_errors() {
        let k = "[500, 0, 320, 0, 500, 240, 0, 0, 1]";
        let cases: Vec<(String, Option<&str>, Option<&str>, &str)> = vec![
            ("not json".into(), None, None, "invalid JSON"),
            ("[1, 2]".into(), None, None, "expected a JSON object"),
            (
                format!(r#"{{"a": {{"cam_K": {k}, "depth_scale": 1}}}}"#),
                Some("a"),
                None,
                "integer",
            ),
            (
                format!(r#"{{"-1": {{"cam_K": {k}, "depth_scale": 1}}}}"#),
                Some("-1"),
                None,
                "integer",
            ),
            (r#"{"0": 5}"#.into(), Some("0"), None, "object"),
            (
                r#"{"0": {"depth_scale": 1}}"#.into(),
                Some("0"),
                Some("cam_K"),
                "missing",
            ),
            (
                r#"{"0": {"cam_K": [500, 0, 320, 0, 500, 240, 0, 0], "depth_scale": 1}}"#.into(),
                Some("0"),
                Some("cam_K"),
                "expected 9 numbers, found 8",
            ),
            (
                r#"{"0": {"cam_K": "x", "depth_scale": 1}}"#.into(),
                Some("0"),
                Some("cam_K"),
                "array",
            ),
            (
                r#"{"0": {"cam_K": [500, 0, 320, 0, "a", 240, 0, 0, 1], "depth_scale": 1}}"#.into(),
                Some("0"),
                Some("cam_K"),
                "value 5",
            ),
            (
                r#"{"0": {"cam_K": [0, 0, 320, 0, 500, 240, 0, 0, 1], "depth_scale": 1}}"#.into(),
                Some("0"),
                Some("cam_K"),
                "positive",
            ),
            (
                r#"{"0": {"cam_K": [500, 0, 320, 0, -1, 240, 0, 0, 1], "depth_scale": 1}}"#.into(),
                Some("0"),
                Some("cam_K"),
                "positive",
            ),
            (
                r#"{"0": {"cam_K": [500, 1, 320, 0, 500, 240, 0, 0, 1], "depth_scale": 1}}"#.into(),
                Some("0"),
                Some("cam_K"),
                "skew",
            ),
            (
                r#"{"0": {"cam_K": [500, 0, 320, 0, 500, 240, 0, 0, 2], "depth_scale": 1}}"#.into(),
                Some("0"),
                Some("cam_K"),
                "last row",
            ),
            (
                format!(r#"{{"7": {{"cam_K": {k}}}}}"#),
                Some("7"),
                Some("depth_scale"),
                "missing",
            ),
            (
                format!(r#"{{"7": {{"cam_K": {k}, "depth_scale": 0}}}}"#),
                Some("7"),
                Some("depth_scale"),
                "positive",
            ),
            (
                format!(r#"{{"7": {{"cam_K": {k}, "depth_scale": -0.1}}}}"#),
                Some("7"),
                Some("depth_scale"),
                "positive",
            ),
            (
                format!(r#"{{"7": {{"cam_K": {k}, "depth_scale": null}}}}"#),
                Some("7"),
                Some("depth_scale"),
                "number",
            ),
            (
                format!(
                    r#"{{"1": {{"cam_K": {k}, "depth_scale": 1}}, "01": {{"cam_K": {k}, "depth_scale": 1}}}}"#
                ),
                Some("1"),
                None,
                "more than once",
            ),
        ];
        for (text, want_id, want_key, want_msg) in cases {
            let (id, key, display) = scene_error(&text);
            assert_eq!(id.as_deref(), want_id, "{text}: {display}");
            assert_eq!(key.as_deref(), want_key, "{text}: {display}");
            assert!(display.contains(want_msg), "{text}: {display}");
            assert!(display.starts_with("scene_camera.json: "), "{display}");
            if let Some(id) = want_id {
                assert!(display.contains(&format!("image '{id}'")), "{display}");
            }
            if let Some(key) = want_key {
                assert!(display.contains(&format!("key '{key}'")), "{display}");
            }
        }
    }

    #[test]
    fn scene_camera_file_io() {
        let dir = std::env::temp_dir().join(format!("bop_io_sc_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = scene_camera_path(&dir);
        assert_eq!(path, dir.join("scene_camera.json"));
        write_scene_camera(std::fs::File::create(&path).unwrap(), &sample_cams()).unwrap();
        assert_cams_close(&read_scene_camera(&path).unwrap(), &sample_cams());
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(matches!(read_scene_camera(&path), Err(BopError::Io { .. })));
    }

    // ----- depth PNG -----

    fn sample_depth() -> DepthImage {
        let (width, height) = (7u32, 5u32);
        let mut data: Vec<u16> = (0..width * height).map(|i| (i * 1871) as u16).collect();
        data[3] = u16::MAX;
        data[4] = 0x0102;
        DepthImage {
            width,
            height,
            data,
        }
    }

    fn encode(img: &DepthImage) -> Vec<u8> {
        let mut buf = Vec::new();
        write_depth_png(&mut buf, img).unwrap();
        buf
    }

    fn png_message(r: Result<DepthImage, BopError>) -> String {
        match r {
            Err(BopError::Png { file, message }) => {
                assert_eq!(file, "d.png");
                message
            }
            other => panic!("expected a Png error, got {other:?}"),
        }
    }

    #[test]
    fn depth_png_round_trip() {
        let img = sample_depth();
        let bytes = encode(&img);
        let back = decode_depth_png(&bytes, "d.png").unwrap();
        assert_eq!(back, img);
        assert_eq!(back.get(3, 0), Some(u16::MAX));
        assert_eq!(back.get(4, 0), Some(0x0102));
        assert_eq!(back.get(7, 0), None);
        assert_eq!(back.get(0, 5), None);
    }

    #[test]
    fn depth_png_file_io_and_path() {
        let dir = std::env::temp_dir().join(format!("bop_io_depth_{}", std::process::id()));
        let path = depth_png_path(&dir, 42);
        assert_eq!(path, dir.join("depth").join("000042.png"));
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let img = sample_depth();
        write_depth_png(std::fs::File::create(&path).unwrap(), &img).unwrap();
        assert_eq!(read_depth_png(&path).unwrap(), img);
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(matches!(read_depth_png(&path), Err(BopError::Io { .. })));
    }

    #[test]
    fn depth_png_rejects_8_bit() {
        let mut buf = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut buf, 4, 3);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[7u8; 12]).unwrap();
            w.finish().unwrap();
        }
        let msg = png_message(decode_depth_png(&buf, "d.png"));
        assert!(msg.contains("found 8-bit greyscale"), "{msg}");
    }

    #[test]
    fn depth_png_rejects_16_bit_rgb() {
        let mut buf = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut buf, 2, 2);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Sixteen);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[1u8; 24]).unwrap();
            w.finish().unwrap();
        }
        let msg = png_message(decode_depth_png(&buf, "d.png"));
        assert!(msg.contains("found 16-bit RGB"), "{msg}");
    }

    #[test]
    fn depth_png_rejects_huge_dimensions() {
        // Only the header is valid; the size check must come first.
        let mut buf = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut buf, 8192, 8192);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Sixteen);
            let w = enc.write_header().unwrap();
            drop(w);
        }
        let msg = png_message(decode_depth_png(&buf, "d.png"));
        assert!(msg.contains("8192x8192"), "{msg}");
    }

    #[test]
    fn depth_png_truncated_or_corrupt_is_error_not_panic() {
        let bytes = encode(&sample_depth());
        for len in 0..bytes.len() {
            let r = decode_depth_png(&bytes[..len], "d.png");
            // A cut inside the trailing IEND chunk may still decode fully.
            if let Ok(img) = &r {
                assert_eq!(img, &sample_depth(), "truncated at {len}");
                continue;
            }
            png_message(r);
        }
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x5a;
            let _ = decode_depth_png(&b, "d.png");
        }
        png_message(decode_depth_png(b"not a png at all", "d.png"));
    }

    #[test]
    fn write_depth_png_rejects_inconsistent_image() {
        let bad = DepthImage {
            width: 3,
            height: 2,
            data: vec![0; 5],
        };
        let mut buf = Vec::new();
        assert!(matches!(
            write_depth_png(&mut buf, &bad),
            Err(BopError::Png { .. })
        ));
        let empty = DepthImage {
            width: 0,
            height: 0,
            data: vec![],
        };
        assert!(matches!(
            write_depth_png(&mut buf, &empty),
            Err(BopError::Png { .. })
        ));
    }

    /// The results CSV, scene_camera.json and a depth PNG that are a FIFO, `/dev/zero` or a
    /// directory: refused at once naming the file (a FIFO blocked for ever before); an I/O
    /// error says its cause once (no `source()`).
    #[test]
    fn non_regular_bop_files_are_refused_at_once() {
        let dir = std::env::temp_dir().join(format!("dexrig-bop-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("x.fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        for (p, needle) in [
            (fifo.as_path(), "a FIFO"),
            (Path::new("/dev/zero"), "a character device"),
            (dir.as_path(), "a directory"),
        ] {
            let name = p.display().to_string();
            for e in [
                read_estimates(p).err().unwrap(),
                read_scene_camera(p).err().unwrap(),
                read_depth_png(p).err().unwrap(),
            ] {
                let text = e.to_string();
                assert!(text.contains(&name) && text.contains(needle), "{text}");
                assert!(std::error::Error::source(&e).is_none(), "{text}");
            }
        }
        let e = read_estimates(&dir.join("missing.csv")).err().unwrap();
        assert!(std::error::Error::source(&e).is_none(), "{e}");
        assert!(e.to_string().contains("missing.csv"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}

// ---------------------------------------------------------------------------
// Detection targets: BOP test_targets, or the object ids of scene_gt.json
// ---------------------------------------------------------------------------

/// One detection target: find `inst_count` instances of `obj_id` in image `im_id`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Target {
    /// BOP scene id (`None` from a `scene_gt.json`, which does not say it).
    pub scene_id: Option<u32>,
    /// BOP image id.
    pub im_id: u32,
    /// BOP object id.
    pub obj_id: u32,
    /// Instances of the object in the image.
    pub inst_count: u32,
}

fn json_u32(v: &serde_json::Value, key: &str, at: &str, file: &str) -> Result<u32, BopError> {
    v.get(key)
        .and_then(serde_json::Value::as_u64)
        .and_then(|n| u32::try_from(n).ok())
        .ok_or_else(|| BopError::Targets {
            file: file.to_string(),
            message: format!("{at}: key '{key}': missing or not a non-negative integer below 2^32"),
        })
}

/// Parses a BOP `test_targets` file: a JSON list of `{"scene_id", "im_id", "obj_id",
/// "inst_count"}`.
pub fn parse_targets(text: &str, file: &str) -> Result<Vec<Target>, BopError> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| BopError::Targets {
        file: file.to_string(),
        message: format!("not JSON: {e}"),
    })?;
    let list = v.as_array().ok_or_else(|| BopError::Targets {
        file: file.to_string(),
        message: "not a JSON list of targets".into(),
    })?;
    let mut out = Vec::with_capacity(list.len());
    for (i, t) in list.iter().enumerate() {
        let at = format!("target {i}");
        out.push(Target {
            scene_id: Some(json_u32(t, "scene_id", &at, file)?),
            im_id: json_u32(t, "im_id", &at, file)?,
            obj_id: json_u32(t, "obj_id", &at, file)?,
            inst_count: json_u32(t, "inst_count", &at, file)?.max(1),
        });
    }
    Ok(out)
}

/// Parses the object ids of a `scene_gt.json` (`{"im_id": [{"obj_id": …, …}, …]}`), and
/// nothing else: its poses are never read. Instances of one object in one image are counted.
pub fn parse_scene_gt_targets(text: &str, file: &str) -> Result<Vec<Target>, BopError> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| BopError::Targets {
        file: file.to_string(),
        message: format!("not JSON: {e}"),
    })?;
    let map = v.as_object().ok_or_else(|| BopError::Targets {
        file: file.to_string(),
        message: "not a JSON object keyed by image id".into(),
    })?;
    let mut counts: BTreeMap<(u32, u32), u32> = BTreeMap::new();
    for (k, list) in map {
        let im_id: u32 = k.parse().map_err(|_| BopError::Targets {
            file: file.to_string(),
            message: format!("image '{k}': the key is not an image id"),
        })?;
        let list = list.as_array().ok_or_else(|| BopError::Targets {
            file: file.to_string(),
            message: format!("image '{k}': not a list of objects"),
        })?;
        for (i, o) in list.iter().enumerate() {
            let obj = json_u32(o, "obj_id", &format!("image '{k}' object {i}"), file)?;
            *counts.entry((im_id, obj)).or_insert(0) += 1;
        }
    }
    Ok(counts
        .into_iter()
        .map(|((im_id, obj_id), inst_count)| Target {
            scene_id: None,
            im_id,
            obj_id,
            inst_count,
        })
        .collect())
}

/// Reads a BOP `test_targets` file ([`parse_targets`]).
pub fn read_targets(path: &Path) -> Result<Vec<Target>, BopError> {
    let text = read_text_capped(
        path,
        MAX_TARGETS_BYTES,
        "MAX_TARGETS_BYTES",
        "the targets file",
    )?;
    parse_targets(&text, &path.display().to_string())
}

/// Reads the object ids of a `scene_gt.json` ([`parse_scene_gt_targets`]).
pub fn read_scene_gt_targets(path: &Path) -> Result<Vec<Target>, BopError> {
    let text = read_text_capped(
        path,
        MAX_TARGETS_BYTES,
        "MAX_TARGETS_BYTES",
        "scene_gt.json",
    )?;
    parse_scene_gt_targets(&text, &path.display().to_string())
}
