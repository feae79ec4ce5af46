//! `[hand] shape_file`: a subject's hand shape, saved once it is estimated and loaded on later
//! runs so a subject is calibrated once.
//!
//! JSON, for example:
//! `{"model": "builtin", "side": "right", "shape": {"scale": 1.08, "palm": 0.97, "girth": 1.1,
//! "fingers": [1, 1.02, 0.98, 1, 1.01], "betas": [0, …]}, "sets": 8, "points": 7400,
//! "energy_before": 2.1e-4, "energy_after": 1.4e-4}`. Only `shape` is read back; the rest
//! records where it came from.

use std::path::Path;

use dexrig_fit::hand::HandShape;

/// A shape file that cannot be used; each names the file and the field.
#[derive(Debug, thiserror::Error)]
pub enum ShapeFileError {
    /// Not readable or writable.
    #[error("{path}: {cause}")]
    Io {
        /// File.
        path: String,
        /// Cause (in the message only, not also a `source()`, so `{:#}` chains print it once).
        cause: std::io::Error,
    },
    /// Not a regular file, over [`MAX_SHAPE_FILE_BYTES`], or unreadable ([`dexrig_files`]'s
    /// rule; the message names the file, and there is no `source()`).
    #[error(transparent)]
    File(dexrig_files::FileError),
    /// Not JSON, or no usable `shape`.
    #[error("{path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// serde's message (names the field).
        message: String,
    },
    /// A field out of range.
    #[error("{path}: field 'shape.{field}': {message}")]
    Value {
        /// File.
        path: String,
        /// Field, e.g. `fingers[2]`.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// What a shape file holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShapeRecord {
    /// The tracker's hand model (`builtin`, `mano`, `gltf`).
    #[serde(default)]
    pub model: String,
    /// `right` or `left`.
    #[serde(default)]
    pub side: String,
    /// The shape.
    pub shape: HandShape,
    /// Sets it was estimated from.
    #[serde(default)]
    pub sets: usize,
    /// Points over those sets.
    #[serde(default)]
    pub points: usize,
    /// Joint energy at the model's own shape (m², mean over points).
    #[serde(default)]
    pub energy_before: f64,
    /// Joint energy at the estimate.
    #[serde(default)]
    pub energy_after: f64,
}

/// Checks a shape's ranges: scales 0.5–2, β within ±5.
///
/// # Errors
/// The first field out of range, named.
pub fn validate(shape: &HandShape, path: &str) -> Result<(), ShapeFileError> {
    let bad = |field: String, v: f64, range: &str| ShapeFileError::Value {
        path: path.to_owned(),
        field,
        message: format!("{v}: use {range}"),
    };
    let scale_ok = |v: f64| v.is_finite() && (0.5..=2.0).contains(&v);
    for (name, v) in [
        ("scale", shape.scale),
        ("palm", shape.palm),
        ("girth", shape.girth),
    ] {
        if !scale_ok(v) {
            return Err(bad(name.into(), v, "0.5 to 2"));
        }
    }
    for (i, v) in shape.fingers.iter().enumerate() {
        if !scale_ok(*v) {
            return Err(bad(format!("fingers[{i}]"), *v, "0.5 to 2"));
        }
    }
    for (i, v) in shape.betas.iter().enumerate() {
        if !(v.is_finite() && v.abs() <= 5.0) {
            return Err(bad(format!("betas[{i}]"), *v, "-5 to 5"));
        }
    }
    Ok(())
}

/// Largest shape file read (bytes): 64 KiB. A saved shape is about 1 KB of JSON.
pub const MAX_SHAPE_FILE_BYTES: u64 = 64 << 10;

/// Loads a shape file, through the one file-reading rule ([`dexrig_files`]): a regular file
/// only (a FIFO, device or directory is refused without blocking), at most
/// [`MAX_SHAPE_FILE_BYTES`], capped while reading.
///
/// # Errors
/// The file is not a regular file, too large, unreadable, not JSON, has no `shape`, or a
/// field is out of range.
pub fn load(path: &Path) -> Result<ShapeRecord, ShapeFileError> {
    let name = path.display().to_string();
    let text = dexrig_files::read_to_string_capped(
        path,
        MAX_SHAPE_FILE_BYTES,
        "the hand shape file ([hand] shape_file)",
    )
    .map_err(ShapeFileError::File)?;
    let rec: ShapeRecord = serde_json::from_str(&text).map_err(|e| ShapeFileError::Parse {
        path: name.clone(),
        message: e.to_string(),
    })?;
    validate(&rec.shape, &name)?;
    Ok(rec)
}

/// Saves a shape file: written beside it, then renamed over it, so a crash never leaves half a
/// file.
///
/// # Errors
/// The folder is not writable.
pub fn save(path: &Path, rec: &ShapeRecord) -> Result<(), ShapeFileError> {
    let name = path.display().to_string();
    let io = |cause| ShapeFileError::Io {
        path: name.clone(),
        cause,
    };
    let text = serde_json::to_string_pretty(rec).map_err(|e| ShapeFileError::Parse {
        path: name.clone(),
        message: e.to_string(),
    })?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text + "\n").map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn a_saved_shape_loads_back_and_bad_fields_are_named() {
        let dir = std::env::temp_dir().join(format!("dexrig-shape-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("subject.json");
        let mut shape = HandShape {
            scale: 1.07,
            ..HandShape::default()
        };
        shape.fingers[3] = 0.93;
        let rec = ShapeRecord {
            model: "builtin".into(),
            side: "right".into(),
            shape,
            sets: 8,
            points: 900,
            energy_before: 2e-4,
            energy_after: 1e-4,
        };
        save(&p, &rec).unwrap();
        assert_eq!(load(&p).unwrap(), rec);
        // Only the shape is needed; older files without palm/girth read as 1.
        std::fs::write(
            &p,
            r#"{"shape": {"scale": 1.1, "fingers": [1,1,1,1,1], "betas": [0,0,0,0,0,0,0,0,0,0]}}"#,
        )
        .unwrap();
        let s = load(&p).unwrap().shape;
        assert_eq!((s.scale, s.palm, s.girth), (1.1, 1.0, 1.0));
        std::fs::write(
            &p,
            r#"{"shape": {"scale": 1.1, "fingers": [1,1,7,1,1], "betas": [0,0,0,0,0,0,0,0,0,0]}}"#,
        )
        .unwrap();
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("subject.json") && e.contains("fingers[2]"),
            "{e}"
        );
        std::fs::write(&p, "{not json").unwrap();
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("subject.json"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A shape file that is a FIFO, a device, a directory or over the cap is refused at
    /// once, naming the file (it is loaded whenever it exists, so `/dev/zero` was read
    /// without end before).
    #[test]
    fn non_regular_and_oversized_shape_files_are_refused() {
        let dir = std::env::temp_dir().join(format!("dexrig-shape-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("shape.fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        for (p, needle) in [
            (fifo.clone(), "a FIFO"),
            (std::path::PathBuf::from("/dev/zero"), "a character device"),
            (dir.clone(), "a directory"),
        ] {
            let e = load(&p).unwrap_err();
            let text = e.to_string();
            assert!(
                text.contains(&p.display().to_string()) && text.contains(needle),
                "{text}"
            );
            assert!(std::error::Error::source(&e).is_none(), "{text}");
        }
        let big = dir.join("big.json");
        std::fs::write(&big, vec![b' '; MAX_SHAPE_FILE_BYTES as usize + 1]).unwrap();
        let e = load(&big).unwrap_err().to_string();
        assert!(e.contains("big.json") && e.contains("cap"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
