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

/// Loads a shape file.
///
/// # Errors
/// The file is unreadable, not JSON, has no `shape`, or a field is out of range.
pub fn load(path: &Path) -> Result<ShapeRecord, ShapeFileError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|cause| ShapeFileError::Io {
        path: name.clone(),
        cause,
    })?;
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
}
