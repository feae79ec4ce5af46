//! Loading a real MANO hand model, converted once to JSON, into a [`HandModel`].
//!
//! **Licence.** MANO (Romero, Tzionas and Black, 2017) is available only from the MANO website
//! (`mano.is.tue.mpg.de`), after registering, under the MANO licence. This project never ships
//! the model, a converted copy or anything derived from it: every user brings their own file.
//!
//! **Conversion.** The official `MANO_RIGHT.pkl` / `MANO_LEFT.pkl` hold chumpy objects and a
//! scipy sparse matrix. Convert each once with
//!
//! ```text
//! python3 scripts/mano_pkl_to_json.py MANO_RIGHT.pkl MANO_RIGHT.json
//! ```
//!
//! which needs only numpy (chumpy and scipy are stubbed), then load the JSON with
//! [`load_mano_json_file`].
//!
//! **The JSON document** is one object (other keys are ignored); `V` is the number of vertices
//! (778 for MANO), lengths are metres:
//!
//! | key | shape | what |
//! |---|---|---|
//! | `v_template` | V × 3 | rest vertices (m) |
//! | `f` | F × 3 | triangles (vertex indices) |
//! | `weights` | V × 16 | dense skinning weights |
//! | `J_regressor` | 16 × V | dense joint regressor |
//! | `kintree_table` | 2 × 16 | parents (the root's is any number, e.g. 4294967295 or −1), ids 0..15 |
//! | `shapedirs` | V × 3 × 10 | shape blend shapes (m per unit beta) |
//! | `posedirs` | V × 3 × 135 | pose blend shapes (m per unit of `(R_k − I)`, k = 1..15, row-major) |
//! | `hands_components` | 45 × 45 | PCA basis, row c is component c |
//! | `hands_mean` | 45 | PCA mean (rad) |
//! | `side` (optional) | `"right"` / `"left"` | default right |
//! | `tips` (optional) | 5 | fingertip vertices thumb, index, middle, ring, pinky; default 745, 317, 444, 556, 673 |
//!
//! **What the loader does.** It checks every size (V from `v_template`, 16 joints, 10 betas,
//! 135 = 15 × 9 pose features), that numbers are finite, indices in range and the kinematic tree
//! MANO's; then: skinning weights keep each vertex's 4 largest weights, renormalised to sum 1
//! (the largest weight dropped is reported in [`ManoLoadReport::max_dropped_weight`]); the
//! regressor is stored sparse and `joints_template = J_regressor · v_template`; MANO carries no
//! joint limits, so every component gets the wide symmetric limits ±π/2; faces at the open wrist
//! (touching, or with a vertex within 10 mm of, a vertex on a boundary edge) take no data
//! association, since that is where the forearm continues.
//!
//! **Caps** against hostile files: at most 100,000 vertices and 400,000 faces, at most 128 MiB of
//! JSON, and every array is checked against its expected length while it is parsed, so memory
//! stays proportional to a legitimate model of at most that size.

use std::collections::HashMap;
use std::fmt;
use std::marker::PhantomData;
use std::path::Path;

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;

use super::model::{joint_parent, HandModel, JointLimits, Side, SkinWeights, NUM_JOINTS};
use crate::math::Vec3;

/// Most vertices accepted.
const MAX_VERTICES: usize = 100_000;
/// Most faces accepted (a closed mesh has about 2 V).
const MAX_FACES: usize = 4 * MAX_VERTICES;
/// Most bytes of MANO JSON accepted: 128 MiB (a converted MANO model is about 10 MB). With
/// the vertex and face caps this bounds what a file can make the loader hold: the text plus
/// at most about 400 MB of arrays (posedirs at [`MAX_VERTICES`] is 324 MB), under 1 GiB.
/// [`load_mano_json_file`] refuses a larger file by its size before reading it, and a FIFO or
/// device at once.
pub const MAX_MANO_JSON_BYTES: u64 = 128 << 20;
/// Shape coefficients.
const NUM_BETAS: usize = 10;
/// Pose blend-shape features: 15 joints × 9 entries of `R − I`.
const NUM_POSE_FEATURES: usize = 135;
/// PCA components and joint-rotation components.
const NUM_PCA: usize = 45;
/// MANO's right-hand fingertip vertices: thumb, index, middle, ring, pinky.
const DEFAULT_TIPS: [u32; 5] = [745, 317, 444, 556, 673];
/// Faces with a vertex this close (m) to a vertex of the open wrist boundary take no
/// association.
const WRIST_MARGIN_M: f64 = 0.010;

/// Errors from loading a converted MANO model. Every variant names the file (or the source
/// label given by the caller) and, where there is one, the key and element.
#[derive(Debug, thiserror::Error)]
pub enum ManoError {
    /// The file could not be read.
    #[error("{source_name}: cannot read MANO file: {error}")]
    Io {
        /// File path or source label.
        source_name: String,
        /// Underlying IO error.
        #[source]
        error: std::io::Error,
    },
    /// The input is larger than the loader accepts.
    #[error("{source_name}: {bytes} bytes is more than the {max} bytes a MANO JSON file may have")]
    TooLarge {
        /// File path or source label.
        source_name: String,
        /// Size of the input (bytes).
        bytes: u64,
        /// The cap (bytes).
        max: u64,
    },
    /// Not JSON, not an object, or a value of the wrong JSON type or too long (the message
    /// names the key and element where the parser knows them).
    #[error("{source_name}: not a valid MANO JSON document: {message}")]
    Json {
        /// File path or source label.
        source_name: String,
        /// What the parser said.
        message: String,
    },
    /// A required key is absent.
    #[error(
        "{source_name}: key '{key}' is missing (convert the .pkl with scripts/mano_pkl_to_json.py)"
    )]
    MissingKey {
        /// File path or source label.
        source_name: String,
        /// The key.
        key: &'static str,
    },
    /// A value has the wrong size, is not finite, is out of range or is inconsistent.
    #[error("{source_name}: key '{key}': {message}")]
    Invalid {
        /// File path or source label.
        source_name: String,
        /// The key.
        key: &'static str,
        /// What is wrong, naming the element.
        message: String,
    },
}

/// What loading a MANO model found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ManoLoadReport {
    /// The largest skinning weight dropped by keeping only the 4 largest per vertex, as a share
    /// of its vertex's total weight (MANO rows sum to 1, so this is the weight itself); 0 when
    /// no vertex has more than 4 influences.
    pub max_dropped_weight: f64,
    /// Vertices.
    pub vertices: usize,
    /// Triangles.
    pub faces: usize,
}

/// Serde's and serde_json's messages end in " at line L column C"; the outermost error adds
/// that again, so inner messages drop it.
fn strip_position(msg: &str) -> &str {
    if let Some((head, tail)) = msg.rsplit_once(" at line ") {
        let mut parts = tail.split(" column ");
        let is_num = |s: Option<&str>| {
            s.is_some_and(|s| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()))
        };
        if is_num(parts.next()) && is_num(parts.next()) && parts.next().is_none() {
            return head;
        }
    }
    msg
}

/// A JSON array of at most `N` elements; a longer one fails while it is parsed, so a hostile
/// file cannot make the parser allocate more than a model of the accepted size needs. Errors
/// inside are prefixed with the element's index path (`element [12][1]: …`).
struct Capped<T, const N: usize>(Vec<T>);

impl<'de, T: Deserialize<'de>, const N: usize> Deserialize<'de> for Capped<T, N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct CappedVisitor<T, const N: usize>(PhantomData<T>);
        impl<'de, T: Deserialize<'de>, const N: usize> Visitor<'de> for CappedVisitor<T, N> {
            type Value = Capped<T, N>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "an array of at most {N} values")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                loop {
                    let i = out.len();
                    let next = seq.next_element::<T>().map_err(|e| {
                        let msg = e.to_string();
                        let msg = strip_position(&msg);
                        match msg.strip_prefix("element ") {
                            Some(rest) if rest.starts_with('[') => {
                                de::Error::custom(format_args!("element [{i}]{rest}"))
                            }
                            _ => de::Error::custom(format_args!("element [{i}]: {msg}")),
                        }
                    })?;
                    let Some(x) = next else { break };
                    if i == N {
                        return Err(de::Error::custom(format_args!(
                            "more than {N} values, expected {N}"
                        )));
                    }
                    out.push(x);
                }
                Ok(Capped(out))
            }
        }
        d.deserialize_seq(CappedVisitor::<T, N>(PhantomData))
    }
}

/// Rows of `f64`: at most `R` rows of at most `C` values.
type Rows<const R: usize, const C: usize> = Capped<Capped<f64, C>, R>;

macro_rules! keyed {
    ($($name:ident: $key:literal => $ty:ty;)*) => {$(
        /// Parses the key's value, naming the key in any error.
        fn $name<'de, D: Deserializer<'de>>(d: D) -> Result<Option<$ty>, D::Error> {
            <$ty>::deserialize(d)
                .map(Some)
                .map_err(|e| de::Error::custom(format_args!("key '{}': {}", $key, strip_position(&e.to_string()))))
        }
    )*};
}

keyed! {
    de_v_template: "v_template" => Rows<MAX_VERTICES, 3>;
    de_f: "f" => Rows<MAX_FACES, 3>;
    de_weights: "weights" => Rows<MAX_VERTICES, NUM_JOINTS>;
    de_j_regressor: "J_regressor" => Rows<NUM_JOINTS, MAX_VERTICES>;
    de_kintree: "kintree_table" => Rows<2, NUM_JOINTS>;
    de_shapedirs: "shapedirs" => Capped<Rows<3, NUM_BETAS>, MAX_VERTICES>;
    de_posedirs: "posedirs" => Capped<Rows<3, NUM_POSE_FEATURES>, MAX_VERTICES>;
    de_components: "hands_components" => Rows<NUM_PCA, NUM_PCA>;
    de_mean: "hands_mean" => Capped<f64, NUM_PCA>;
    de_side: "side" => String;
    de_tips: "tips" => Capped<f64, 5>;
}

/// The JSON document as parsed, before validation.
#[derive(Deserialize)]
struct RawMano {
    #[serde(default, deserialize_with = "de_v_template")]
    v_template: Option<Rows<MAX_VERTICES, 3>>,
    #[serde(default, deserialize_with = "de_f")]
    f: Option<Rows<MAX_FACES, 3>>,
    #[serde(default, deserialize_with = "de_weights")]
    weights: Option<Rows<MAX_VERTICES, NUM_JOINTS>>,
    #[serde(default, rename = "J_regressor", deserialize_with = "de_j_regressor")]
    j_regressor: Option<Rows<NUM_JOINTS, MAX_VERTICES>>,
    #[serde(default, deserialize_with = "de_kintree")]
    kintree_table: Option<Rows<2, NUM_JOINTS>>,
    #[serde(default, deserialize_with = "de_shapedirs")]
    shapedirs: Option<Capped<Rows<3, NUM_BETAS>, MAX_VERTICES>>,
    #[serde(default, deserialize_with = "de_posedirs")]
    posedirs: Option<Capped<Rows<3, NUM_POSE_FEATURES>, MAX_VERTICES>>,
    #[serde(default, deserialize_with = "de_components")]
    hands_components: Option<Rows<NUM_PCA, NUM_PCA>>,
    #[serde(default, deserialize_with = "de_mean")]
    hands_mean: Option<Capped<f64, NUM_PCA>>,
    #[serde(default, deserialize_with = "de_side")]
    side: Option<String>,
    #[serde(default, deserialize_with = "de_tips")]
    tips: Option<Capped<f64, 5>>,
}

/// Flattens one level of `Capped`.
fn rows<T, const R: usize, const C: usize>(r: Capped<Capped<T, C>, R>) -> Vec<Vec<T>> {
    r.0.into_iter().map(|c| c.0).collect()
}

/// Validation context: the source label.
struct Ctx<'a> {
    name: &'a str,
}

impl Ctx<'_> {
    fn invalid(&self, key: &'static str, message: String) -> ManoError {
        ManoError::Invalid {
            source_name: self.name.to_string(),
            key,
            message,
        }
    }

    fn required<T>(&self, key: &'static str, v: Option<T>) -> Result<T, ManoError> {
        v.ok_or_else(|| ManoError::MissingKey {
            source_name: self.name.to_string(),
            key,
        })
    }

    /// `rows` is `n_rows × n_cols` of finite numbers.
    fn matrix(
        &self,
        key: &'static str,
        rows: &[Vec<f64>],
        n_rows: usize,
        rows_what: &str,
        n_cols: usize,
    ) -> Result<(), ManoError> {
        if rows.len() != n_rows {
            return Err(self.invalid(
                key,
                format!("{} rows, expected {n_rows} ({rows_what})", rows.len()),
            ));
        }
        for (i, row) in rows.iter().enumerate() {
            if row.len() != n_cols {
                return Err(self.invalid(
                    key,
                    format!("row {i} has {} values, expected {n_cols}", row.len()),
                ));
            }
            if let Some(j) = row.iter().position(|x| !x.is_finite()) {
                return Err(self.invalid(
                    key,
                    format!("row {i}, value {j} is not finite ({})", row[j]),
                ));
            }
        }
        Ok(())
    }

    /// `blocks` is `V × 3 × n` of finite numbers.
    fn blocks(
        &self,
        key: &'static str,
        blocks: &[Vec<Vec<f64>>],
        v: usize,
        n: usize,
    ) -> Result<(), ManoError> {
        if blocks.len() != v {
            return Err(self.invalid(
                key,
                format!(
                    "{} rows, expected {v} (one per vertex of 'v_template')",
                    blocks.len()
                ),
            ));
        }
        for (i, b) in blocks.iter().enumerate() {
            if b.len() != 3 {
                return Err(self.invalid(
                    key,
                    format!("row {i} has {} coordinates, expected 3", b.len()),
                ));
            }
            for (r, row) in b.iter().enumerate() {
                if row.len() != n {
                    return Err(self.invalid(
                        key,
                        format!(
                            "row {i}, coordinate {r} has {} values, expected {n}",
                            row.len()
                        ),
                    ));
                }
                if let Some(j) = row.iter().position(|x| !x.is_finite()) {
                    return Err(self.invalid(
                        key,
                        format!(
                            "row {i}, coordinate {r}, value {j} is not finite ({})",
                            row[j]
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// `x` as an index below `bound`.
    fn index(
        &self,
        key: &'static str,
        what: &dyn Fn() -> String,
        x: f64,
        bound: usize,
        bound_what: &str,
    ) -> Result<u32, ManoError> {
        if x >= 0.0 && x.fract() == 0.0 && x < bound as f64 {
            Ok(x as u32)
        } else {
            Err(self.invalid(
                key,
                format!(
                    "{} is {x}, expected an integer below {bound} ({bound_what})",
                    what()
                ),
            ))
        }
    }
}

/// The 4 largest (positive) weights of a dense row, largest first, renormalised to sum 1, and
/// the largest weight dropped as a share of the row's total positive weight. `None` when the
/// row has no positive weight or its sum is not finite.
pub(super) fn top4(row: &[f64]) -> Option<(SkinWeights, f64)> {
    let total: f64 = row.iter().filter(|w| **w > 0.0).sum();
    if !total.is_finite() || total <= 0.0 {
        return None;
    }
    let mut order: Vec<usize> = (0..row.len()).collect();
    order.sort_by(|&a, &b| row[b].total_cmp(&row[a]).then(a.cmp(&b)));
    let kept: Vec<usize> = order
        .iter()
        .copied()
        .take(4)
        .filter(|&j| row[j] > 0.0)
        .collect();
    let kept_sum: f64 = kept.iter().map(|&j| row[j]).sum();
    let mut sw = SkinWeights {
        joints: [0; 4],
        weights: [0.0; 4],
    };
    for (s, &j) in kept.iter().enumerate() {
        sw.joints[s] = j as u8;
        sw.weights[s] = row[j] / kept_sum;
    }
    let dropped = (0..row.len())
        .filter(|j| !kept.contains(j))
        .map(|j| row[j].abs())
        .fold(0.0, f64::max);
    Some((sw, dropped / total))
}

/// Faces at the open boundary (the wrist): a face with a vertex within [`WRIST_MARGIN_M`] of a
/// vertex on an edge used by only one face.
fn wrist_faces(vertices: &[Vec3], faces: &[[u32; 3]]) -> Vec<bool> {
    let mut edges: HashMap<(u32, u32), u32> = HashMap::with_capacity(faces.len() * 3);
    for f in faces {
        for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
            *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    let mut boundary = vec![false; vertices.len()];
    for (&(a, b), &n) in &edges {
        if n == 1 {
            for i in [a, b] {
                if let Some(slot) = boundary.get_mut(i as usize) {
                    *slot = true;
                }
            }
        }
    }
    // Boundary vertices hashed into cells of the margin's size: a vertex's neighbours within
    // the margin lie in its own or the 26 adjacent cells.
    let cell = |p: &Vec3| [p.x, p.y, p.z].map(|c| (c / WRIST_MARGIN_M).floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, _) in boundary.iter().enumerate().filter(|(_, b)| **b) {
        grid.entry(cell(&vertices[i])).or_default().push(i);
    }
    let near: Vec<bool> = vertices
        .iter()
        .zip(&boundary)
        .map(|(p, &b)| {
            if b {
                return true;
            }
            let c = cell(p);
            for dx in -1..=1i64 {
                for dy in -1..=1i64 {
                    for dz in -1..=1i64 {
                        let key = [
                            c[0].saturating_add(dx),
                            c[1].saturating_add(dy),
                            c[2].saturating_add(dz),
                        ];
                        if let Some(list) = grid.get(&key) {
                            if list
                                .iter()
                                .any(|&q| (vertices[q] - p).norm() <= WRIST_MARGIN_M)
                            {
                                return true;
                            }
                        }
                    }
                }
            }
            false
        })
        .collect();
    faces
        .iter()
        .map(|f| {
            f.iter()
                .any(|&i| near.get(i as usize).copied().unwrap_or(false))
        })
        .collect()
}

/// Loads a converted MANO model (the JSON document described in the module docs) from `bytes`;
/// `source_name` labels errors. Returns the model, in its hand frame (metres), with shape and
/// pose blend shapes, sparse joint regressor, PCA basis, fingertips, joint limits of ±π/2 on
/// every axis-angle component (MANO has none) and the wrist faces marked no-association; and a
/// report of what the conversion dropped.
pub fn load_mano_json(
    bytes: &[u8],
    source_name: &str,
) -> Result<(HandModel, ManoLoadReport), ManoError> {
    if bytes.len() as u64 > MAX_MANO_JSON_BYTES {
        return Err(ManoError::TooLarge {
            source_name: source_name.to_string(),
            bytes: bytes.len() as u64,
            max: MAX_MANO_JSON_BYTES,
        });
    }
    let raw: RawMano = serde_json::from_slice(bytes).map_err(|e| ManoError::Json {
        source_name: source_name.to_string(),
        message: e.to_string(),
    })?;
    convert(raw, &Ctx { name: source_name })
}

/// Reads and loads a converted MANO JSON file (see [`load_mano_json`]); errors name the path.
pub fn load_mano_json_file(path: &Path) -> Result<(HandModel, ManoLoadReport), ManoError> {
    let source_name = path.display().to_string();
    let bytes = super::gltf_hand::read_file_capped(
        path,
        MAX_MANO_JSON_BYTES,
        "MAX_MANO_JSON_BYTES",
        "the MANO JSON file",
    )
    .map_err(|error| ManoError::Io {
        source_name: source_name.clone(),
        error,
    })?;
    load_mano_json(&bytes, &source_name)
}

/// Validates the parsed document `raw` and builds the model (hand frame, m) and the report;
/// `ctx` names the source in errors. Keys are checked in the order of the module docs' table.
fn convert(raw: RawMano, ctx: &Ctx<'_>) -> Result<(HandModel, ManoLoadReport), ManoError> {
    let v_template = read_vertices(ctx, raw.v_template)?;
    let nv = v_template.len();
    let faces = read_faces(ctx, raw.f, nv)?;
    let (weights, max_dropped_weight) = read_skin_weights(ctx, raw.weights, nv)?;
    let (j_regressor, joints_template) = read_joint_regressor(ctx, raw.j_regressor, &v_template)?;
    check_kintree(ctx, raw.kintree_table)?;
    let shapedirs = read_shapedirs(ctx, raw.shapedirs, nv)?;
    let posedirs = read_posedirs(ctx, raw.posedirs, nv)?;
    let (hands_components, hands_mean) = read_pca(ctx, raw.hands_components, raw.hands_mean)?;
    let side = read_side(ctx, raw.side.as_deref())?;
    let tips = read_tips(ctx, raw.tips, nv)?;

    let limits: JointLimits =
        [[(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2); 3]; 15];
    let no_association = wrist_faces(&v_template, &faces);
    let report = ManoLoadReport {
        max_dropped_weight,
        vertices: nv,
        faces: faces.len(),
    };
    let model = HandModel {
        side,
        v_template,
        faces,
        weights,
        joints_template,
        j_regressor: Some(j_regressor),
        shapedirs: Some(shapedirs),
        posedirs: Some(posedirs),
        hands_components,
        hands_mean,
        tips,
        tip_offsets: None,
        limits,
        no_association,
    };
    Ok((model, report))
}

/// `v_template`: the rest vertices (m), at least one.
fn read_vertices(
    ctx: &Ctx<'_>,
    v_template: Option<Rows<MAX_VERTICES, 3>>,
) -> Result<Vec<Vec3>, ManoError> {
    let v_rows = rows(ctx.required("v_template", v_template)?);
    let nv = v_rows.len();
    if nv == 0 {
        return Err(ctx.invalid("v_template", "no vertices".into()));
    }
    ctx.matrix("v_template", &v_rows, nv, "one per vertex", 3)?;
    Ok(v_rows.iter().map(|r| Vec3::new(r[0], r[1], r[2])).collect())
}

/// `f`: the triangles, at least one, over `nv` vertices, none repeating a vertex.
fn read_faces(
    ctx: &Ctx<'_>,
    f: Option<Rows<MAX_FACES, 3>>,
    nv: usize,
) -> Result<Vec<[u32; 3]>, ManoError> {
    let f_rows = rows(ctx.required("f", f)?);
    if f_rows.is_empty() {
        return Err(ctx.invalid("f", "no faces".into()));
    }
    ctx.matrix("f", &f_rows, f_rows.len(), "one per face", 3)?;
    let mut faces = Vec::with_capacity(f_rows.len());
    for (i, r) in f_rows.iter().enumerate() {
        let mut tri = [0u32; 3];
        for (c, (&x, out)) in r.iter().zip(tri.iter_mut()).enumerate() {
            *out = ctx.index(
                "f",
                &|| format!("face {i}, corner {c}"),
                x,
                nv,
                "the number of vertices",
            )?;
        }
        if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
            return Err(ctx.invalid(
                "f",
                format!(
                    "face {i} repeats a vertex ({}, {}, {})",
                    tri[0], tri[1], tri[2]
                ),
            ));
        }
        faces.push(tri);
    }
    Ok(faces)
}

/// `weights`: the 4 largest skinning weights of each of the `nv` vertices' rows, and the
/// largest weight dropped.
fn read_skin_weights(
    ctx: &Ctx<'_>,
    weights: Option<Rows<MAX_VERTICES, NUM_JOINTS>>,
    nv: usize,
) -> Result<(Vec<SkinWeights>, f64), ManoError> {
    let w_rows = rows(ctx.required("weights", weights)?);
    ctx.matrix(
        "weights",
        &w_rows,
        nv,
        "one per vertex of 'v_template'",
        NUM_JOINTS,
    )?;
    let mut weights = Vec::with_capacity(nv);
    let mut max_dropped_weight = 0.0f64;
    for (i, r) in w_rows.iter().enumerate() {
        let (sw, dropped) = top4(r).ok_or_else(|| {
            ctx.invalid(
                "weights",
                format!("row {i} has no positive weight (or its sum overflows)"),
            )
        })?;
        weights.push(sw);
        max_dropped_weight = max_dropped_weight.max(dropped);
    }
    Ok((weights, max_dropped_weight))
}

/// A joint regressor stored sparse: per joint, its (vertex, weight) pairs of nonzero weight.
type SparseRegressor = Vec<Vec<(u32, f64)>>;

/// `J_regressor`, stored sparse, and the template joints it regresses from `v_template` (m).
fn read_joint_regressor(
    ctx: &Ctx<'_>,
    j_regressor: Option<Rows<NUM_JOINTS, MAX_VERTICES>>,
    v_template: &[Vec3],
) -> Result<(SparseRegressor, [Vec3; NUM_JOINTS]), ManoError> {
    let j_rows = rows(ctx.required("J_regressor", j_regressor)?);
    ctx.matrix(
        "J_regressor",
        &j_rows,
        NUM_JOINTS,
        "one per joint",
        v_template.len(),
    )?;
    let j_regressor: SparseRegressor = j_rows
        .iter()
        .map(|r| {
            r.iter()
                .enumerate()
                .filter(|(_, w)| **w != 0.0)
                .map(|(v, w)| (v as u32, *w))
                .collect()
        })
        .collect();
    drop(j_rows);
    let mut joints_template = [Vec3::zeros(); NUM_JOINTS];
    for (row, out) in j_regressor.iter().zip(joints_template.iter_mut()) {
        *out = row.iter().map(|&(v, w)| v_template[v as usize] * w).sum();
    }
    Ok((j_regressor, joints_template))
}

/// `kintree_table`: the kinematic tree must be MANO's (ids in order, MANO's parents).
fn check_kintree(
    ctx: &Ctx<'_>,
    kintree_table: Option<Rows<2, NUM_JOINTS>>,
) -> Result<(), ManoError> {
    let k_rows = rows(ctx.required("kintree_table", kintree_table)?);
    if k_rows.len() != 2 {
        return Err(ctx.invalid(
            "kintree_table",
            format!("{} rows, expected 2 (parents, ids)", k_rows.len()),
        ));
    }
    for (i, row) in k_rows.iter().enumerate() {
        if row.len() != NUM_JOINTS {
            return Err(ctx.invalid(
                "kintree_table",
                format!("row {i} has {} values, expected {NUM_JOINTS}", row.len()),
            ));
        }
    }
    for (j, &id) in k_rows[1].iter().enumerate() {
        if id != j as f64 {
            return Err(ctx.invalid(
                "kintree_table",
                format!("joint {j}: id {id}, expected {j} (ids in order 0..15)"),
            ));
        }
    }
    for (j, &parent) in k_rows[0].iter().enumerate().skip(1) {
        let expected = joint_parent(j).map_or(-1.0, |p| p as f64);
        if parent != expected {
            return Err(ctx.invalid(
                "kintree_table",
                format!("joint {j} has parent {parent}, expected {expected} (MANO's tree [root,0,1,2,0,4,5,0,7,8,0,10,11,0,13,14])"),
            ));
        }
    }
    Ok(())
}

/// The blend shapes under `key`: `nv` blocks (one per vertex) of 3 rows of `N` finite
/// numbers.
fn read_blocks<const N: usize>(
    ctx: &Ctx<'_>,
    key: &'static str,
    blocks: Option<Capped<Rows<3, N>, MAX_VERTICES>>,
    nv: usize,
) -> Result<Vec<Vec<Vec<f64>>>, ManoError> {
    let blocks: Vec<Vec<Vec<f64>>> = ctx.required(key, blocks)?.0.into_iter().map(rows).collect();
    ctx.blocks(key, &blocks, nv, N)?;
    Ok(blocks)
}

/// `shapedirs`: the shape blend shapes (m per unit beta), per vertex 3 × 10, row-major.
fn read_shapedirs(
    ctx: &Ctx<'_>,
    shapedirs: Option<Capped<Rows<3, NUM_BETAS>, MAX_VERTICES>>,
    nv: usize,
) -> Result<Vec<[f64; 30]>, ManoError> {
    let s_blocks = read_blocks(ctx, "shapedirs", shapedirs, nv)?;
    Ok(s_blocks
        .iter()
        .map(|b| {
            let mut s = [0.0; 30];
            for (r, row) in b.iter().enumerate() {
                s[r * NUM_BETAS..(r + 1) * NUM_BETAS].copy_from_slice(row);
            }
            s
        })
        .collect())
}

/// `posedirs`: the pose blend shapes (m per unit of `R − I`), flat (vertex, coordinate,
/// feature).
fn read_posedirs(
    ctx: &Ctx<'_>,
    posedirs: Option<Capped<Rows<3, NUM_POSE_FEATURES>, MAX_VERTICES>>,
    nv: usize,
) -> Result<Vec<f64>, ManoError> {
    let p_blocks = read_blocks(ctx, "posedirs", posedirs, nv)?;
    let mut posedirs = Vec::with_capacity(nv * 3 * NUM_POSE_FEATURES);
    for b in &p_blocks {
        for row in b {
            posedirs.extend_from_slice(row);
        }
    }
    Ok(posedirs)
}

/// `hands_components` (45 × 45, flattened row by row) and `hands_mean` (45, rad): the PCA.
fn read_pca(
    ctx: &Ctx<'_>,
    hands_components: Option<Rows<NUM_PCA, NUM_PCA>>,
    hands_mean: Option<Capped<f64, NUM_PCA>>,
) -> Result<(Vec<f64>, [f64; NUM_PCA]), ManoError> {
    let c_rows = rows(ctx.required("hands_components", hands_components)?);
    ctx.matrix(
        "hands_components",
        &c_rows,
        NUM_PCA,
        "one per component",
        NUM_PCA,
    )?;
    let hands_components: Vec<f64> = c_rows.concat();
    let mean = ctx.required("hands_mean", hands_mean)?.0;
    if mean.len() != NUM_PCA {
        return Err(ctx.invalid(
            "hands_mean",
            format!("{} values, expected {NUM_PCA}", mean.len()),
        ));
    }
    if let Some(j) = mean.iter().position(|x| !x.is_finite()) {
        return Err(ctx.invalid(
            "hands_mean",
            format!("value {j} is not finite ({})", mean[j]),
        ));
    }
    let mut hands_mean = [0.0; NUM_PCA];
    hands_mean.copy_from_slice(&mean);
    Ok((hands_components, hands_mean))
}

/// `side`: `"right"` (the default when absent) or `"left"`, in any case.
fn read_side(ctx: &Ctx<'_>, side: Option<&str>) -> Result<Side, ManoError> {
    match side.map(str::to_ascii_lowercase).as_deref() {
        None | Some("right") => Ok(Side::Right),
        Some("left") => Ok(Side::Left),
        Some(other) => {
            Err(ctx.invalid("side", format!("{other:?}, expected \"right\" or \"left\"")))
        }
    }
}

/// `tips`: the 5 fingertip vertices (thumb, index, middle, ring, pinky) below `nv`; MANO's
/// [`DEFAULT_TIPS`] when absent, if the model has those vertices.
fn read_tips(
    ctx: &Ctx<'_>,
    tips: Option<Capped<f64, 5>>,
    nv: usize,
) -> Result<[u32; 5], ManoError> {
    let Some(t) = tips else {
        if let Some(&bad) = DEFAULT_TIPS.iter().find(|&&t| t as usize >= nv) {
            return Err(ctx.invalid(
                "tips",
                format!("absent, and the default MANO fingertip vertex {bad} is out of range for {nv} vertices; give 'tips'"),
            ));
        }
        return Ok(DEFAULT_TIPS);
    };
    if t.0.len() != 5 {
        return Err(ctx.invalid(
            "tips",
            format!(
                "{} values, expected 5 (thumb, index, middle, ring, pinky)",
                t.0.len()
            ),
        ));
    }
    let mut tips = [0u32; 5];
    for (k, (&x, out)) in t.0.iter().zip(tips.iter_mut()).enumerate() {
        *out = ctx.index(
            "tips",
            &|| format!("tip {k}"),
            x,
            nv,
            "the number of vertices",
        )?;
    }
    Ok(tips)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top4_keeps_the_largest_and_reports_the_largest_dropped() {
        let mut row = [0.0; 16];
        row[4] = 0.4;
        row[2] = 0.25;
        row[9] = 0.08;
        row[0] = 0.15;
        row[1] = 0.12;
        let (sw, dropped) = top4(&row).unwrap();
        assert_eq!(sw.joints, [4, 2, 0, 1]);
        for (w, e) in sw.weights.iter().zip([0.4, 0.25, 0.15, 0.12]) {
            assert!((w - e / 0.92).abs() < 1e-15);
        }
        assert!((dropped - 0.08).abs() < 1e-15);
        let mut one = [0.0; 16];
        one[7] = 2.0;
        let (sw, dropped) = top4(&one).unwrap();
        assert_eq!(sw.joints, [7, 0, 0, 0]);
        assert_eq!(sw.weights, [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(dropped, 0.0);
        assert!(top4(&[0.0; 16]).is_none());
    }

    #[test]
    fn wrist_faces_are_open_boundary_and_its_neighbourhood() {
        // A closed tetrahedron far away, an open triangle, and a tetrahedron with one vertex
        // 5 mm from the open triangle.
        let v = [
            [1.0, 1.0, 1.0],
            [1.03, 1.0, 1.0],
            [1.0, 1.03, 1.0],
            [1.0, 1.0, 1.03],
            [0.0, 0.0, 0.0],
            [0.03, 0.0, 0.0],
            [0.0, 0.03, 0.0],
            [0.0, 0.0, 0.005],
            [0.0, 0.0, 0.04],
            [0.03, 0.03, 0.03],
            [-0.03, 0.03, 0.03],
        ]
        .map(Vec3::from);
        let tet = |a: u32, b: u32, c: u32, d: u32| [[a, b, c], [a, c, d], [a, d, b], [b, d, c]];
        let mut faces = tet(0, 1, 2, 3).to_vec();
        faces.push([4, 5, 6]);
        faces.extend(tet(7, 8, 9, 10));
        let flags = wrist_faces(&v, &faces);
        assert_eq!(
            flags,
            [false, false, false, false, true, true, true, true, false]
        );
    }

    #[test]
    fn strip_position_only_strips_a_trailing_position() {
        assert_eq!(strip_position("bad at line 3 column 14"), "bad");
        assert_eq!(strip_position("at line one"), "at line one");
        assert_eq!(
            strip_position("x at line 3 column 1a"),
            "x at line 3 column 1a"
        );
    }

    #[test]
    fn capped_arrays_fail_while_parsing_with_the_element_path() {
        let r: Result<Rows<4, 3>, _> = serde_json::from_str("[[1,2,3],[1,2,3,4]]");
        let msg = r.err().unwrap().to_string();
        assert!(msg.starts_with("element [1]: more than 3 values"), "{msg}");
        let r: Result<Capped<Rows<4, 3>, 2>, _> =
            serde_json::from_str("[[[1,2,3]],[[1,2,3],[1,\"x\",3]]]");
        let msg = r.err().unwrap().to_string();
        assert!(
            msg.starts_with("element [1][1][1]: invalid type: string"),
            "{msg}"
        );
        assert_eq!(msg.matches(" at line ").count(), 1, "{msg}");
    }
}
