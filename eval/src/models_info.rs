//! BOP's `models_info.json` (the objects' symmetries), parsed and checked at the door: every
//! entry of every object must be usable before any is used. No IO here: `dexrig eval
//! --models-info` reads the file (a regular file, at most [`MAX_MODELS_INFO_BYTES`]) and
//! passes its text.
//!
//! Keys are the objects' ids as strings (dexrig uses the YCB id); per object,
//! `symmetries_discrete` lists 4×4 row-major matrices with `t` in mm, and
//! `symmetries_continuous` lists `{"axis": [3], "offset": [3] (mm)}`; other fields
//! (`diameter`, `min_x`, …) are ignored. Each object is checked as
//! [`checked_symmetry_transformations`] does (a rigid motion each, at most
//! [`MAX_DISCRETE_SYMMETRIES`] / [`MAX_CONTINUOUS_SYMMETRIES`] entries and
//! [`MAX_SYMMETRY_TRANSFORMATIONS`] transformations), and the 4×4's last row must be
//! `0 0 0 1`.
//!
//! [`MAX_SYMMETRY_TRANSFORMATIONS`]: crate::object::MAX_SYMMETRY_TRANSFORMATIONS

use std::collections::BTreeMap;

use crate::object::{
    checked_symmetry_transformations, symmetries_none, ContinuousSymmetry, Symmetry,
    BOP_MAX_SYM_DISC_STEP, MAX_CONTINUOUS_SYMMETRIES, MAX_DISCRETE_SYMMETRIES,
};
use crate::EvalError;

/// Largest `models_info.json` read (bytes): 16 MiB. BOP's are a few KB (21 YCB objects:
/// about 6 KB).
pub const MAX_MODELS_INFO_BYTES: u64 = 16 << 20;

/// Most objects a `models_info.json` may list: 10,000 (BOP's datasets have at most a few
/// hundred).
pub const MAX_MODELS_INFO_OBJECTS: usize = 10_000;

#[derive(Debug, Clone, Default, serde::Deserialize)]
struct RawEntry {
    #[serde(default)]
    symmetries_discrete: Vec<Vec<f64>>,
    #[serde(default)]
    symmetries_continuous: Vec<RawContinuous>,
}

#[derive(Debug, Clone, serde::Deserialize)]
struct RawContinuous {
    axis: [f64; 3],
    offset: [f64; 3],
}

/// The objects of a checked `models_info.json`: each object's symmetry transformations
/// (m, the identity included), made once at load.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ModelsInfo {
    objects: BTreeMap<String, Vec<Symmetry>>,
}

impl ModelsInfo {
    /// The symmetry transformations of object `id` (the identity alone for an object that is
    /// not listed, or with no id).
    pub fn symmetries(&self, id: Option<u32>) -> Vec<Symmetry> {
        id.and_then(|i| self.objects.get(&i.to_string()))
            .cloned()
            .unwrap_or_else(symmetries_none)
    }

    /// How many objects it lists.
    pub fn len(&self) -> usize {
        self.objects.len()
    }

    /// Whether it lists none.
    pub fn is_empty(&self) -> bool {
        self.objects.is_empty()
    }
}

/// Parses and checks the text of a `models_info.json` read from `path` (named in errors).
///
/// # Errors
/// [`EvalError::ModelsInfo`] naming the file, the object and the field: text over
/// [`MAX_MODELS_INFO_BYTES`], not JSON of this shape, more than [`MAX_MODELS_INFO_OBJECTS`]
/// objects, a discrete symmetry that is not 16 finite values forming a rigid motion, a
/// continuous one with a zero or non-finite axis, or too many of either.
pub fn parse_models_info(text: &str, path: &str) -> Result<ModelsInfo, EvalError> {
    let err = |object: &str, message: String| EvalError::ModelsInfo {
        path: path.to_owned(),
        object: object.to_owned(),
        message,
    };
    if text.len() as u64 > MAX_MODELS_INFO_BYTES {
        return Err(err(
            "*",
            format!(
                "{} bytes, more than the {MAX_MODELS_INFO_BYTES}-byte cap \
                 (MAX_MODELS_INFO_BYTES)",
                text.len()
            ),
        ));
    }
    let raw: BTreeMap<String, RawEntry> = serde_json::from_str(text).map_err(|e| {
        err(
            "*",
            format!("not a BOP models_info.json (an object of objects): {e}"),
        )
    })?;
    if raw.len() > MAX_MODELS_INFO_OBJECTS {
        return Err(err(
            "*",
            format!(
                "{} objects; at most {MAX_MODELS_INFO_OBJECTS} (MAX_MODELS_INFO_OBJECTS)",
                raw.len()
            ),
        ));
    }
    let mut objects = BTreeMap::new();
    for (id, entry) in raw {
        let syms = object_symmetries(&entry).map_err(|m| err(&id, m))?;
        objects.insert(id, syms);
    }
    Ok(ModelsInfo { objects })
}

fn object_symmetries(e: &RawEntry) -> Result<Vec<Symmetry>, String> {
    // Counted before anything is converted (100,000 entries must not cost 100,000 × 315).
    let (nd, nc) = (e.symmetries_discrete.len(), e.symmetries_continuous.len());
    if nd > MAX_DISCRETE_SYMMETRIES {
        return Err(format!(
            "{nd} symmetries_discrete; at most {MAX_DISCRETE_SYMMETRIES} \
             (MAX_DISCRETE_SYMMETRIES)"
        ));
    }
    if nc > MAX_CONTINUOUS_SYMMETRIES {
        return Err(format!(
            "{nc} symmetries_continuous; at most {MAX_CONTINUOUS_SYMMETRIES} \
             (MAX_CONTINUOUS_SYMMETRIES)"
        ));
    }
    let mut discrete = Vec::with_capacity(nd);
    for (i, v) in e.symmetries_discrete.iter().enumerate() {
        let field = format!("symmetries_discrete[{i}]");
        if v.len() != 16 {
            return Err(format!(
                "{field}: {} values; expected 16 (4×4 row-major, t in mm)",
                v.len()
            ));
        }
        if let Some(k) = v.iter().position(|x| !x.is_finite()) {
            return Err(format!("{field}: value {k} is {}: not finite", v[k]));
        }
        if v[12..] != [0.0, 0.0, 0.0, 1.0] {
            return Err(format!(
                "{field}: last row {:?}; a rigid motion's is [0, 0, 0, 1]",
                &v[12..]
            ));
        }
        discrete.push(Symmetry {
            r: [[v[0], v[1], v[2]], [v[4], v[5], v[6]], [v[8], v[9], v[10]]],
            t: [v[3] / 1000.0, v[7] / 1000.0, v[11] / 1000.0],
        });
    }
    let continuous: Vec<ContinuousSymmetry> = e
        .symmetries_continuous
        .iter()
        .map(|c| ContinuousSymmetry {
            axis: c.axis,
            offset: c.offset.map(|x| x / 1000.0),
        })
        .collect();
    checked_symmetry_transformations(&discrete, &continuous, BOP_MAX_SYM_DISC_STEP).map_err(|e| {
        match e {
            EvalError::InvalidModel(m) => m,
            other => other.to_string(),
        }
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn a_bop_models_info_loads_with_bop_toolkits_counts() {
        let text = r#"{"2": {"diameter": 0.0, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]},
                       "13": {"diameter": 1.0, "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]},
                       "5": {"diameter": 3.0}}"#;
        let m = parse_models_info(text, "models_info.json").unwrap();
        assert_eq!(m.len(), 3);
        assert_eq!(m.symmetries(Some(2)).len(), 2);
        assert_eq!(m.symmetries(Some(13)).len(), 315);
        assert_eq!(m.symmetries(Some(5)), symmetries_none());
        assert_eq!(m.symmetries(Some(99)), symmetries_none());
        assert_eq!(m.symmetries(None), symmetries_none());
    }

    /// A "symmetry" that is not a rigid motion (2·I, a reflection, a shear, a projective
    /// last row) is refused at load, naming the file, the object and the entry.
    #[test]
    fn non_rigid_symmetries_are_refused_naming_file_object_and_entry() {
        for (m, needle) in [
            (
                "[2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1]",
                "not orthonormal",
            ),
            (
                "[-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]",
                "determinant",
            ),
            (
                "[1, 0.3, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]",
                "not orthonormal",
            ),
            (
                "[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1]",
                "last row",
            ),
            ("[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]", "expected 16"),
        ] {
            let text = format!(
                r#"{{"7": {{"symmetries_discrete": [[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1], {m}]}}}}"#
            );
            let e = parse_models_info(&text, "mi.json").unwrap_err().to_string();
            assert!(
                e.contains("mi.json")
                    && e.contains("object '7'")
                    && e.contains("symmetries_discrete[1]")
                    && e.contains(needle),
                "{m}: {e}"
            );
        }
        for (c, needle) in [
            (r#"{"axis": [0, 0, 0], "offset": [0, 0, 0]}"#, "axis"),
            (
                r#"{"axis": [1e200, 1e200, 0], "offset": [0, 0, 0]}"#,
                "axis",
            ),
        ] {
            let text = format!(r#"{{"7": {{"symmetries_continuous": [{c}]}}}}"#);
            let e = parse_models_info(&text, "mi.json").unwrap_err().to_string();
            assert!(
                e.contains("symmetries_continuous[0]") && e.contains(needle),
                "{e}"
            );
        }
        // 1e400 is not a JSON number serde accepts.
        let e = parse_models_info(
            r#"{"7": {"symmetries_continuous": [{"axis": [1e400, 0, 0], "offset": [0, 0, 0]}]}}"#,
            "mi.json",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("mi.json") && e.contains("models_info"), "{e}");
    }

    /// 100,000 continuous (or discrete) symmetries: refused at once by their count (eval
    /// hung making 31.5 million transformations before).
    #[test]
    fn a_hundred_thousand_symmetries_end_quickly_with_an_error() {
        let one = r#"{"axis": [0, 0, 1], "offset": [0, 0, 0]}"#;
        let text = format!(
            r#"{{"3": {{"symmetries_continuous": [{}]}}}}"#,
            vec![one; 100_000].join(",")
        );
        let e = parse_models_info(&text, "mi.json").unwrap_err().to_string();
        assert!(
            e.contains("100000 symmetries_continuous") && e.contains("MAX_CONTINUOUS_SYMMETRIES"),
            "{e}"
        );
        let one = "[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]";
        let text = format!(
            r#"{{"3": {{"symmetries_discrete": [{}]}}}}"#,
            vec![one; 100_000].join(",")
        );
        let e = parse_models_info(&text, "mi.json").unwrap_err().to_string();
        assert!(e.contains("100000 symmetries_discrete"), "{e}");
        // Within the per-list caps but over the product cap: 1 continuous × 10 discrete.
        let text = format!(
            r#"{{"3": {{"symmetries_discrete": [{}], "symmetries_continuous": [{{"axis": [0, 0, 1], "offset": [0, 0, 0]}}]}}}}"#,
            [one; 10].join(",")
        );
        let e = parse_models_info(&text, "mi.json").unwrap_err().to_string();
        assert!(e.contains("MAX_SYMMETRY_TRANSFORMATIONS"), "{e}");
    }

    #[test]
    fn oversized_and_malformed_text_is_refused_naming_the_file() {
        let big = " ".repeat(MAX_MODELS_INFO_BYTES as usize + 1);
        let e = parse_models_info(&big, "mi.json").unwrap_err().to_string();
        assert!(
            e.contains("mi.json") && e.contains("MAX_MODELS_INFO_BYTES"),
            "{e}"
        );
        let e = parse_models_info("[1, 2]", "mi.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("mi.json"), "{e}");
    }
}
