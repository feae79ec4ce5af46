//! A skinned glTF 2.0 hand with the WebXR Hand Input skeleton (25 joints: `wrist`, 4 thumb
//! joints, 5 per finger), mapped onto MANO's 16-joint tree and DexYCB's 21 keypoints, so that
//! it is posed by the same 51 parameters as every other [`HandModel`].
//!
//! **Mapping** (WebXR joint → MANO joint):
//!
//! | MANO | WebXR |
//! |---|---|
//! | 0 wrist | `wrist`, and every `*-metacarpal` of the four fingers (the palm is rigid) |
//! | index 1 / 2 / 3 (MCP, PIP, DIP) | `index-finger-phalanx-proximal` / `-intermediate` / `-distal` |
//! | middle 4–6, pinky 7–9, ring 10–12 | the same three joints of that finger |
//! | thumb 13 / 14 / 15 (CMC, MCP, IP) | `thumb-metacarpal` / `thumb-phalanx-proximal` / `thumb-phalanx-distal` |
//! | tips (keypoints 16–20) | `*-tip`, carried rigidly by the finger's last joint |
//!
//! Skin weights of the WebXR joints are summed onto their MANO joint, then the 4 largest are
//! kept and renormalised.
//!
//! **Hand frame.** The file's rest pose is moved into the frame of the built-in default hand,
//! so a parameter means the same motion on both: origin at the `wrist` joint, x towards the
//! middle finger's MCP, y towards the thumb for a right hand (away from it for a left hand),
//! z out of the back of the hand. Each MANO joint's rest frame is that hand frame (MANO's
//! convention), so joint rotations are axis-angles in the hand frame's axes: flexion of a
//! finger is about +y. The WebXR rest pose is an open, nearly flat hand (bends of 1–16°), so
//! θ = 0 is an open hand on both models.
//!
//! **Wrist.** The mesh runs on past the `wrist` joint into the forearm; faces behind the wrist
//! (x < 0) take no data association.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Point3};

use super::mano::top4;
use super::model::{HandModel, JointLimits, Side, SkinWeights, NUM_JOINTS, TIP_JOINTS};
use crate::math::Vec3;

/// The 25 WebXR Hand Input joint names, in the order of the spec.
pub const WEBXR_JOINTS: [&str; 25] = [
    "wrist",
    "thumb-metacarpal",
    "thumb-phalanx-proximal",
    "thumb-phalanx-distal",
    "thumb-tip",
    "index-finger-metacarpal",
    "index-finger-phalanx-proximal",
    "index-finger-phalanx-intermediate",
    "index-finger-phalanx-distal",
    "index-finger-tip",
    "middle-finger-metacarpal",
    "middle-finger-phalanx-proximal",
    "middle-finger-phalanx-intermediate",
    "middle-finger-phalanx-distal",
    "middle-finger-tip",
    "ring-finger-metacarpal",
    "ring-finger-phalanx-proximal",
    "ring-finger-phalanx-intermediate",
    "ring-finger-phalanx-distal",
    "ring-finger-tip",
    "pinky-finger-metacarpal",
    "pinky-finger-phalanx-proximal",
    "pinky-finger-phalanx-intermediate",
    "pinky-finger-phalanx-distal",
    "pinky-finger-tip",
];

/// The WebXR joint at each MANO joint (0 wrist; 1–3 index; 4–6 middle; 7–9 pinky; 10–12
/// ring; 13–15 thumb).
pub const MANO_FROM_WEBXR: [&str; NUM_JOINTS] = [
    "wrist",
    "index-finger-phalanx-proximal",
    "index-finger-phalanx-intermediate",
    "index-finger-phalanx-distal",
    "middle-finger-phalanx-proximal",
    "middle-finger-phalanx-intermediate",
    "middle-finger-phalanx-distal",
    "pinky-finger-phalanx-proximal",
    "pinky-finger-phalanx-intermediate",
    "pinky-finger-phalanx-distal",
    "ring-finger-phalanx-proximal",
    "ring-finger-phalanx-intermediate",
    "ring-finger-phalanx-distal",
    "thumb-metacarpal",
    "thumb-phalanx-proximal",
    "thumb-phalanx-distal",
];

/// The WebXR tip joints in the model's tip order (thumb, index, middle, ring, pinky).
pub const WEBXR_TIPS: [&str; 5] = [
    "thumb-tip",
    "index-finger-tip",
    "middle-finger-tip",
    "ring-finger-tip",
    "pinky-finger-tip",
];

/// The MANO joint that skins the vertices a WebXR joint skins.
fn mano_joint_of(name: &str) -> Option<usize> {
    if name.ends_with("-metacarpal") && name != "thumb-metacarpal" {
        return Some(0);
    }
    if let Some(j) = MANO_FROM_WEBXR.iter().position(|n| *n == name) {
        return Some(j);
    }
    // Tips carry no vertices in practice; if they do, they move with the last joint.
    let tip = WEBXR_TIPS.iter().position(|n| *n == name)?;
    Some(TIP_JOINTS[tip])
}

/// Why a glTF hand could not be loaded. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum GltfHandError {
    /// The file could not be read.
    #[error("{file}: cannot read glTF hand: {error}")]
    Io {
        /// The file.
        file: String,
        /// The IO error.
        #[source]
        error: std::io::Error,
    },
    /// Not a valid glTF 2.0 document (JSON, GLB container or validation).
    #[error("{file}: not a valid glTF 2.0 file: {message}")]
    Format {
        /// The file.
        file: String,
        /// What the parser said.
        message: String,
    },
    /// A valid glTF file that is not a usable WebXR hand.
    #[error("{file}: {message}")]
    Content {
        /// The file.
        file: String,
        /// What is missing or wrong (names the node, accessor or joint).
        message: String,
    },
}

/// What the loader found and did.
#[derive(Debug, Clone)]
pub struct GltfHandReport {
    /// Vertices in the file's primitive.
    pub file_vertices: usize,
    /// Vertices after merging exact duplicates (UV and normal seams).
    pub vertices: usize,
    /// Triangles kept.
    pub faces: usize,
    /// Triangles dropped (degenerate after merging).
    pub dropped_faces: usize,
    /// The largest skin weight dropped by keeping 4 influences per vertex.
    pub max_dropped_weight: f64,
    /// `T_hand_file`: the rigid map from the file's scene frame into the hand frame.
    pub hand_from_file: Matrix4<f64>,
    /// Every WebXR joint's rest position (m, file scene frame), by name.
    pub file_joints: BTreeMap<String, Vec3>,
}

/// Loads a WebXR glTF hand from `path` (`.glb` or `.gltf` with embedded buffers). `side` is
/// the hand the file holds; a file whose thumb lies on the other side is refused.
///
/// # Errors
/// An unreadable file, an invalid glTF document, or one without a skinned mesh whose skin
/// holds the 25 WebXR joints; every message names the file.
pub fn load_gltf_hand_file(
    path: &Path,
    side: Side,
) -> Result<(HandModel, GltfHandReport), GltfHandError> {
    let name = path.display().to_string();
    let bytes = read_file_capped(
        path,
        MAX_GLTF_FILE_BYTES,
        "MAX_GLTF_FILE_BYTES",
        "the glTF hand file",
    )
    .map_err(|error| GltfHandError::Io {
        file: name.clone(),
        error,
    })?;
    load_gltf_hand(&bytes, side, &name)
}

/// Largest glTF hand file [`load_gltf_hand_file`] reads: 64 MiB (the WebXR hands are about
/// 95 KB). A larger file is refused by its size before it is read.
pub const MAX_GLTF_FILE_BYTES: u64 = 64 << 20;

/// Most elements the loader reads from one accessor (vertices, indices, joints): 2²⁰. The
/// count of a sparse accessor without a buffer view is not backed by any bytes of the file,
/// so it is checked against this before anything is read; a WebXR hand has about 2 000
/// vertices.
pub const MAX_GLTF_ACCESSOR_COUNT: usize = 1 << 20;

/// Reads at most `cap` bytes of the regular file `path` through `dexrig_files`: a FIFO,
/// device or directory is refused at once (without blocking), a larger file by its size
/// before it is read (or while reading, if it grows); the message names the cap
/// (`cap_name`) but not the path, which the caller's error names once. Shared with the MANO
/// loader.
pub(super) fn read_file_capped(
    path: &Path,
    cap: u64,
    cap_name: &str,
    what: &str,
) -> std::io::Result<Vec<u8>> {
    use dexrig_files::FileError;
    let as_io = |e: FileError| match e {
        FileError::NotRegular { kind, .. } => std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{what} must be a regular file, but this is {kind}"),
        ),
        FileError::TooLarge { cap, .. } => std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than the {cap}-byte cap ({cap_name}); refused"),
        ),
        FileError::Io { cause, .. } => cause,
        other => std::io::Error::other(other.to_string()),
    };
    let file = dexrig_files::open_regular(path, what).map_err(as_io)?;
    if file.metadata()?.len() > cap {
        return Err(as_io(FileError::TooLarge {
            path: path.to_path_buf(),
            what: what.to_owned(),
            cap,
        }));
    }
    dexrig_files::read::read_open_capped(file, path, cap, what).map_err(as_io)
}

/// What an accessor must be for the loader to read it: its element type (`dims` components,
/// e.g. 3 for VEC3, 16 for MAT4) and the component types allowed, each with the `normalized`
/// flag it must carry (glTF 2.0 §3.7.2.1 / §3.7.4: JOINTS unsigned byte/short, not
/// normalized; WEIGHTS float, or normalized unsigned byte/short; indices unsigned
/// byte/short/int; POSITION and inverse bind matrices float).
struct AccessorSpec {
    what: &'static str,
    dims: gltf::accessor::Dimensions,
    types: &'static [(gltf::accessor::DataType, bool)],
}

const POSITIONS: AccessorSpec = AccessorSpec {
    what: "POSITION",
    dims: gltf::accessor::Dimensions::Vec3,
    types: &[(gltf::accessor::DataType::F32, false)],
};
const JOINTS_0: AccessorSpec = AccessorSpec {
    what: "JOINTS_0",
    dims: gltf::accessor::Dimensions::Vec4,
    types: &[
        (gltf::accessor::DataType::U8, false),
        (gltf::accessor::DataType::U16, false),
    ],
};
const WEIGHTS_0: AccessorSpec = AccessorSpec {
    what: "WEIGHTS_0",
    dims: gltf::accessor::Dimensions::Vec4,
    types: &[
        (gltf::accessor::DataType::F32, false),
        (gltf::accessor::DataType::U8, true),
        (gltf::accessor::DataType::U16, true),
    ],
};
const INDICES: AccessorSpec = AccessorSpec {
    what: "indices",
    dims: gltf::accessor::Dimensions::Scalar,
    types: &[
        (gltf::accessor::DataType::U8, false),
        (gltf::accessor::DataType::U16, false),
        (gltf::accessor::DataType::U32, false),
    ],
};
const INVERSE_BIND_MATRICES: AccessorSpec = AccessorSpec {
    what: "inverse bind matrices",
    dims: gltf::accessor::Dimensions::Mat4,
    types: &[(gltf::accessor::DataType::F32, false)],
};

fn dims_name(d: gltf::accessor::Dimensions) -> &'static str {
    use gltf::accessor::Dimensions as D;
    match d {
        D::Scalar => "SCALAR",
        D::Vec2 => "VEC2",
        D::Vec3 => "VEC3",
        D::Vec4 => "VEC4",
        D::Mat2 => "MAT2",
        D::Mat3 => "MAT3",
        D::Mat4 => "MAT4",
    }
}

fn type_name(t: gltf::accessor::DataType) -> &'static str {
    use gltf::accessor::DataType as T;
    match t {
        T::I8 => "BYTE (5120)",
        T::U8 => "UNSIGNED_BYTE (5121)",
        T::I16 => "SHORT (5122)",
        T::U16 => "UNSIGNED_SHORT (5123)",
        T::U32 => "UNSIGNED_INT (5125)",
        T::F32 => "FLOAT (5126)",
    }
}

/// One component at the start of `b` (little-endian), as f64; normalized integers are
/// mapped to [0, 1] (glTF's unsigned normalization).
fn component(t: gltf::accessor::DataType, normalized: bool, b: &[u8]) -> Option<f64> {
    use gltf::accessor::DataType as T;
    let (v, max) = match t {
        T::I8 => (f64::from(i8::from_le_bytes([*b.first()?])), 127.0),
        T::U8 => (f64::from(*b.first()?), 255.0),
        T::I16 => (
            f64::from(i16::from_le_bytes(b.get(..2)?.try_into().ok()?)),
            32767.0,
        ),
        T::U16 => (
            f64::from(u16::from_le_bytes(b.get(..2)?.try_into().ok()?)),
            65535.0,
        ),
        T::U32 => (
            f64::from(u32::from_le_bytes(b.get(..4)?.try_into().ok()?)),
            4_294_967_295.0,
        ),
        T::F32 => return Some(f64::from(f32::from_le_bytes(b.get(..4)?.try_into().ok()?))),
    };
    Some(if normalized { (v / max).max(-1.0) } else { v })
}

/// Reads accessor `a` as `spec` says it must be, without gltf's reader utilities (which
/// panic on a component type or element type they do not expect, and compute
/// `count - 1` and byte ranges unchecked). Everything is checked first, with checked
/// arithmetic: the element and component types and the normalized flag, the count
/// (at most [`MAX_GLTF_ACCESSOR_COUNT`]), the buffer view's and buffer's byte ranges, the
/// stride (at least the element size), and a sparse accessor's count, index type, strictly
/// increasing in-range indices and both of its views. An accessor without a buffer view
/// reads as zeros (then its sparse values), as glTF says. Returns the values, `count × dims`
/// of them, element by element.
fn read_accessor<'s>(
    a: &gltf::Accessor<'_>,
    spec: &AccessorSpec,
    buffers: &dyn Fn(gltf::Buffer<'_>) -> Option<&'s [u8]>,
    file: &str,
) -> Result<Vec<f64>, GltfHandError> {
    let r = AccessorRead::new(a, spec, buffers, file);
    r.check_types()?;
    if r.count > MAX_GLTF_ACCESSOR_COUNT {
        return Err(r.err(format!(
            "{} elements, more than the cap of {MAX_GLTF_ACCESSOR_COUNT} \
             (MAX_GLTF_ACCESSOR_COUNT)",
            r.count
        )));
    }
    let mut out = vec![0.0_f64; r.count * r.n];
    if let Some(v) = a.view() {
        r.read_view(&v, &mut out)?;
    }
    if let Some(sp) = a.sparse() {
        r.read_sparse(&sp, &mut out)?;
    }
    Ok(out)
}

/// One accessor being read by [`read_accessor`]: the accessor, what it must be, where its
/// buffers' bytes lie, the file its errors name, and its layout (read from the accessor,
/// checked by [`AccessorRead::check_types`] before it is relied on).
struct AccessorRead<'r, 's> {
    a: &'r gltf::Accessor<'r>,
    spec: &'r AccessorSpec,
    buffers: &'r dyn Fn(gltf::Buffer<'_>) -> Option<&'s [u8]>,
    file: &'r str,
    /// The component type.
    t: gltf::accessor::DataType,
    /// Whether integer components are normalized.
    normalized: bool,
    /// Elements (not yet checked against [`MAX_GLTF_ACCESSOR_COUNT`]).
    count: usize,
    /// Components per element.
    n: usize,
    /// Bytes per component.
    csize: usize,
    /// Bytes per element: at most 16 × 4.
    elem: usize,
}

impl<'r, 's> AccessorRead<'r, 's> {
    /// The read of `a` as `spec` says; `buffers` gives a buffer's bytes, `file` names errors.
    fn new(
        a: &'r gltf::Accessor<'r>,
        spec: &'r AccessorSpec,
        buffers: &'r dyn Fn(gltf::Buffer<'_>) -> Option<&'s [u8]>,
        file: &'r str,
    ) -> Self {
        let t = a.data_type();
        let n = a.dimensions().multiplicity();
        let csize = t.size();
        Self {
            a,
            spec,
            buffers,
            file,
            t,
            normalized: a.normalized(),
            count: a.count(),
            n,
            csize,
            elem: n * csize,
        }
    }

    /// A content error naming the accessor and its role.
    fn err(&self, message: String) -> GltfHandError {
        GltfHandError::Content {
            file: self.file.to_owned(),
            message: format!(
                "accessor {} ({}): {message}",
                self.a.index(),
                self.spec.what
            ),
        }
    }

    /// The element type and the component type (with its normalized flag) are the spec's.
    fn check_types(&self) -> Result<(), GltfHandError> {
        let (t, dims, normalized) = (self.t, self.a.dimensions(), self.normalized);
        let spec = self.spec;
        if dims != spec.dims {
            return Err(self.err(format!(
                "type {}; expected {}",
                dims_name(dims),
                dims_name(spec.dims)
            )));
        }
        if !spec
            .types
            .iter()
            .any(|&(st, sn)| st == t && sn == normalized)
        {
            let allowed: Vec<String> = spec
                .types
                .iter()
                .map(|&(st, sn)| {
                    format!("{}{}", type_name(st), if sn { " normalized" } else { "" })
                })
                .collect();
            return Err(self.err(format!(
                "componentType {}{}; expected {}",
                type_name(t),
                if normalized { " normalized" } else { "" },
                allowed.join(" or ")
            )));
        }
        Ok(())
    }

    /// The bytes of buffer view `v` (its range checked against its buffer's data); `role`
    /// prefixes the error messages ("" for the accessor's own view).
    fn view_bytes(
        &self,
        v: &gltf::buffer::View<'_>,
        role: &str,
    ) -> Result<&'s [u8], GltfHandError> {
        let b = v.buffer();
        let data = (self.buffers)(b.clone()).ok_or_else(|| {
            self.err(format!(
                "{role}buffer view {} reads buffer {}, which has no data in the file \
                 (only the GLB binary chunk is read)",
                v.index(),
                b.index()
            ))
        })?;
        let data = data.get(..b.length().min(data.len())).unwrap_or(data);
        let end = v.offset().checked_add(v.length());
        end.and_then(|end| data.get(v.offset()..end))
            .ok_or_else(|| {
                self.err(format!(
                    "{role}buffer view {}: bytes {}..+{} are beyond buffer {}'s {} bytes",
                    v.index(),
                    v.offset(),
                    v.length(),
                    b.index(),
                    data.len()
                ))
            })
    }

    /// Reads the `count` elements from the accessor's buffer view `v` into `out` (`count × n`
    /// values), after checking the stride and that every element lies inside the view.
    fn read_view(&self, v: &gltf::buffer::View<'_>, out: &mut [f64]) -> Result<(), GltfHandError> {
        let (a, count, elem) = (self.a, self.count, self.elem);
        let bytes = self.view_bytes(v, "")?;
        let stride = v.stride().unwrap_or(elem);
        if stride < elem {
            return Err(self.err(format!(
                "buffer view {}: byteStride {stride} is less than the {elem}-byte element",
                v.index()
            )));
        }
        if count > 0 {
            let end = (count - 1)
                .checked_mul(stride)
                .and_then(|x| x.checked_add(a.offset()))
                .and_then(|x| x.checked_add(elem));
            if end.is_none_or(|end| end > bytes.len()) {
                return Err(self.err(format!(
                    "{count} elements of {elem} bytes (stride {stride}, offset {}) do not fit \
                     in buffer view {}'s {} bytes",
                    a.offset(),
                    v.index(),
                    bytes.len()
                )));
            }
        }
        for (e, dst) in out.chunks_exact_mut(self.n).enumerate() {
            let at = a.offset() + e * stride; // in range: checked above
            for (c, d) in dst.iter_mut().enumerate() {
                *d = bytes
                    .get(at + c * self.csize..)
                    .and_then(|b| component(self.t, self.normalized, b))
                    .ok_or_else(|| self.err(format!("element {e} is beyond its buffer view")))?;
            }
        }
        Ok(())
    }

    /// Writes the sparse values `sp` over `out`, after checking their count, both views and
    /// that the indices increase strictly and stay below `count`.
    fn read_sparse(
        &self,
        sp: &gltf::accessor::sparse::Sparse<'_>,
        out: &mut [f64],
    ) -> Result<(), GltfHandError> {
        let (count, n, elem) = (self.count, self.n, self.elem);
        let k = sp.count();
        if k == 0 || k > count {
            return Err(self.err(format!(
                "sparse count {k}; it must be between 1 and the accessor's count {count}"
            )));
        }
        let idx = sp.indices();
        let it = match idx.index_type() {
            gltf::accessor::sparse::IndexType::U8 => gltf::accessor::DataType::U8,
            gltf::accessor::sparse::IndexType::U16 => gltf::accessor::DataType::U16,
            gltf::accessor::sparse::IndexType::U32 => gltf::accessor::DataType::U32,
        };
        let ib = self.view_bytes(&idx.view(), "sparse indices: ")?;
        let vb = self.view_bytes(&sp.values().view(), "sparse values: ")?;
        let fits = |bytes: &[u8], offset: usize, size: usize| {
            k.checked_mul(size)
                .and_then(|x| x.checked_add(offset))
                .is_some_and(|end| end <= bytes.len())
        };
        if !fits(ib, idx.offset(), it.size()) || !fits(vb, sp.values().offset(), elem) {
            return Err(self.err(format!(
                "its {k} sparse indices or values do not fit in their buffer views"
            )));
        }
        let mut last: Option<usize> = None;
        for s in 0..k {
            let i = component(it, false, &ib[idx.offset() + s * it.size()..])
                .ok_or_else(|| self.err("sparse index beyond its view".into()))?
                as usize;
            if i >= count || last.is_some_and(|l| i <= l) {
                return Err(self.err(format!(
                    "sparse index {s} is {i}; indices must increase strictly and stay below \
                     the count {count}"
                )));
            }
            last = Some(i);
            let at = sp.values().offset() + s * elem;
            for c in 0..n {
                out[i * n + c] = component(self.t, self.normalized, &vb[at + c * self.csize..])
                    .ok_or_else(|| self.err("sparse value beyond its view".into()))?;
            }
        }
        Ok(())
    }
}

/// Every node's parent. A node that lists itself among its children, or is listed as a
/// child twice (by two parents, or twice by one), is an error: glTF 2.0 §3.5.2 says the
/// nodes form disjoint strict trees, and loader code that assumes so must not see a graph.
fn node_parents(nodes: &[gltf::Node<'_>]) -> Result<Vec<Option<usize>>, String> {
    let mut parent: Vec<Option<usize>> = vec![None; nodes.len()];
    for n in nodes {
        for c in n.children() {
            let c = c.index();
            if c == n.index() {
                return Err(format!("node {c} lists itself as its child"));
            }
            let Some(slot) = parent.get_mut(c) else {
                return Err(format!("node {}: child {c} does not exist", n.index()));
            };
            if let Some(p) = *slot {
                return Err(format!(
                    "node {c} is a child of node {p} and again of node {} (glTF nodes must \
                     form trees: one parent each)",
                    n.index()
                ));
            }
            *slot = Some(n.index());
        }
    }
    Ok(parent)
}

/// Every node's global transform (parents first), `None` for a node whose chain of parents
/// is a cycle. Iterative: a file's deep node chain cannot overflow the stack.
fn global_transforms(
    nodes: &[gltf::Node<'_>],
    parent: &[Option<usize>],
) -> Vec<Option<Matrix4<f64>>> {
    // done[i]: Some(result) once node i is resolved (None inside = unresolvable).
    let mut done: Vec<Option<Option<Matrix4<f64>>>> = vec![None; nodes.len()];
    let mut chain = Vec::new();
    for start in 0..nodes.len() {
        chain.clear();
        let mut i = start;
        // Walk up until a resolved node or a root; more steps than nodes means a cycle.
        let mut above: Option<Matrix4<f64>> = Some(Matrix4::identity());
        loop {
            if let Some(r) = done.get(i).copied().flatten() {
                above = r;
                break;
            }
            if chain.len() > nodes.len() {
                above = None;
                break;
            }
            chain.push(i);
            match parent.get(i).copied().flatten() {
                Some(p) => i = p,
                None => break,
            }
        }
        // Resolve the chain from the top down.
        for &n in chain.iter().rev() {
            let r =
                above.and_then(|g| nodes.get(n).map(|node| g * mat4(node.transform().matrix())));
            if let Some(slot) = done.get_mut(n) {
                if slot.is_none() {
                    *slot = Some(r);
                }
            }
            above = r;
        }
    }
    done.into_iter().map(Option::flatten).collect()
}

fn mat4(m: [[f32; 4]; 4]) -> Matrix4<f64> {
    // glTF matrices are column-major: m[c][r].
    Matrix4::from_fn(|r, c| f64::from(m[c][r]))
}

/// A maker of [`GltfHandError::Content`] errors naming `file`.
fn content_error(file: &str) -> impl Fn(String) -> GltfHandError + '_ {
    move |message| GltfHandError::Content {
        file: file.to_owned(),
        message,
    }
}

/// Loads a WebXR glTF hand from bytes; `file` names it in errors.
///
/// # Errors
/// As [`load_gltf_hand_file`].
pub fn load_gltf_hand(
    bytes: &[u8],
    side: Side,
    file: &str,
) -> Result<(HandModel, GltfHandReport), GltfHandError> {
    let content = content_error(file);
    let doc = parse_gltf(bytes, file)?;
    let blob = doc.blob.as_deref();
    let buffers = |b: gltf::Buffer<'_>| match b.source() {
        gltf::buffer::Source::Bin => blob,
        gltf::buffer::Source::Uri(_) => None,
    };

    // Global node transforms of the default scene (or every root when there is none).
    let nodes: Vec<gltf::Node<'_>> = doc.nodes().collect();
    let global = checked_global_transforms(&nodes, file)?;

    // The skinned mesh node.
    let mesh_node = nodes
        .iter()
        .find(|n| n.mesh().is_some() && n.skin().is_some())
        .ok_or_else(|| content("no node with a skinned mesh".into()))?;
    let (Some(mesh), Some(skin)) = (mesh_node.mesh(), mesh_node.skin()) else {
        return Err(content("no node with a skinned mesh".into()));
    };
    let joints: Vec<gltf::Node<'_>> = skin.joints().collect();
    let skin_joints = read_skin_joints(&skin, &joints, &global, &buffers, file)?;
    let frame = HandFrame::new(&skin_joints.file_joints, side, file)?;
    let prim = read_primitive(&mesh, &buffers, file)?;
    let rest = rest_vertices(&prim, &skin_joints, &joints, &frame, file)?;
    let (faces, dropped_faces) = triangles(&prim.indices, &rest.remap, &rest.v_template, file)?;
    // A mirror in the file frame would turn the faces inside out; keep them counter-clockwise
    // from outside as the file has them (a rotation here, never a reflection).

    let file_joints = skin_joints.file_joints;
    let (joints_template, tip_offsets, tips) =
        joints_and_tips(&file_joints, &frame, &rest.v_template);
    let v_template = rest.v_template;
    let no_association = faces
        .iter()
        .map(|f| f.iter().map(|&i| v_template[i as usize].x).sum::<f64>() / 3.0 < 0.0)
        .collect();
    let report = GltfHandReport {
        file_vertices: prim.positions.len(),
        vertices: v_template.len(),
        faces: faces.len(),
        dropped_faces,
        max_dropped_weight: rest.max_dropped_weight,
        hand_from_file: frame.hand_from_file(),
        file_joints,
    };
    let model = HandModel {
        side,
        v_template,
        faces,
        weights: rest.weights,
        joints_template,
        j_regressor: None,
        shapedirs: None,
        posedirs: None,
        hands_components: super::model::identity_pca(),
        hands_mean: [0.0; 45],
        tips,
        tip_offsets: Some(tip_offsets),
        limits: webxr_limits(side),
        no_association,
    };
    Ok((model, report))
}

/// Parses and validates the glTF document in `bytes` (`.glb` or `.gltf`); `file` names it in
/// errors. Guards the gltf crates' known panics on malformed input first.
fn parse_gltf(bytes: &[u8], file: &str) -> Result<gltf::Gltf, GltfHandError> {
    let format = |message: String| GltfHandError::Format {
        file: file.to_owned(),
        message,
    };
    // gltf-json 1.4.1's validator indexes `accessors` with a primitive's POSITION accessor
    // before checking that index: an out-of-range index panics (found by fuzz_mesh). Parse
    // without validation, check every primitive's attribute accessors exist, then validate;
    // and contain any other panic of the validator, so a bad file is an error, never a panic.
    // gltf 1.4.1's GLB reader subtracts the 12-byte header from the header's length field
    // unchecked (src/binary.rs:252): a length below 12 overflows (a panic with overflow
    // checks; found by cargo-fuzz). Checked here first.
    if let Some(len) = bytes
        .strip_prefix(b"glTF")
        .and_then(|rest| rest.get(4..8))
        .and_then(|l| <[u8; 4]>::try_from(l).ok())
        .map(u32::from_le_bytes)
    {
        if len < 12 {
            return Err(format(format!(
                "GLB header: length {len} is less than the 12-byte header itself"
            )));
        }
    }
    let unvalidated =
        gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| format(e.to_string()))?;
    let json = unvalidated.document.as_json();
    for (m, mesh) in json.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if let Some(a) = prim
                .attributes
                .values()
                .find(|a| a.value() >= json.accessors.len())
            {
                return Err(format(format!(
                    "meshes[{m}].primitives[{p}].attributes: accessor {} does not exist \
                     (the file has {})",
                    a.value(),
                    json.accessors.len()
                )));
            }
        }
    }
    let blob_bytes = unvalidated.blob;
    let json = unvalidated.document.into_json();
    let document = std::panic::catch_unwind(move || gltf::Document::from_json(json))
        .map_err(|_| format("the glTF validator (gltf-json) failed on malformed input".into()))?
        .map_err(|e| format(e.to_string()))?;
    Ok(gltf::Gltf {
        document,
        blob: blob_bytes,
    })
}

/// Every node's global transform (file scene frame, m), after checking that the nodes form
/// trees: a node listed as a child twice, or a chain of parents that loops, is an error
/// (whether or not the hand needs that node). Every entry is `Some`.
fn checked_global_transforms(
    nodes: &[gltf::Node<'_>],
    file: &str,
) -> Result<Vec<Option<Matrix4<f64>>>, GltfHandError> {
    let content = content_error(file);
    let parent = node_parents(nodes).map_err(&content)?;
    let global = global_transforms(nodes, &parent);
    // glTF's nodes form disjoint strict trees: a chain of parents that loops is an error
    // (whether or not the hand needs that node).
    if let Some(i) = global.iter().position(Option::is_none) {
        return Err(content(format!(
            "node {i}: its chain of parents is a cycle (glTF nodes must form trees)"
        )));
    }
    Ok(global)
}

/// The skin's joints as the loader uses them, in the skin's joint order.
struct SkinJoints {
    /// Every joint's rest position (m, file scene frame), by name.
    file_joints: BTreeMap<String, Vec3>,
    /// The MANO joint each skin joint's vertices go to (`None`: not a WebXR hand joint).
    joint_mano: Vec<Option<usize>>,
    /// Each joint's skinning matrix at rest, `G_j · IBM_j` (file scene frame).
    skin_mats: Vec<Matrix4<f64>>,
}

/// Reads the skin's inverse bind matrices and its `joints`' global transforms (`global`, by
/// node) into [`SkinJoints`], and checks that the 25 WebXR joints are among them.
fn read_skin_joints<'s>(
    skin: &gltf::Skin<'_>,
    joints: &[gltf::Node<'_>],
    global: &[Option<Matrix4<f64>>],
    buffers: &dyn Fn(gltf::Buffer<'_>) -> Option<&'s [u8]>,
    file: &str,
) -> Result<SkinJoints, GltfHandError> {
    let content = content_error(file);
    let count_error = |matrices: usize| {
        content(format!(
            "skin '{}': {matrices} inverse bind matrices for {} joints",
            skin.name().unwrap_or("?"),
            joints.len()
        ))
    };
    let ibm: Vec<Matrix4<f64>> = match skin.inverse_bind_matrices() {
        Some(a) => {
            // Checked before reading, so a huge count is never read.
            if a.count() != joints.len() {
                return Err(count_error(a.count()));
            }
            read_accessor(&a, &INVERSE_BIND_MATRICES, buffers, file)?
                .chunks_exact(16)
                // Column-major, as glTF stores matrices.
                .map(Matrix4::from_column_slice)
                .collect()
        }
        None => vec![Matrix4::identity(); joints.len()],
    };
    if ibm.len() != joints.len() {
        return Err(count_error(ibm.len()));
    }
    let mut file_joints = BTreeMap::new();
    let mut joint_mano = Vec::with_capacity(joints.len());
    let mut skin_mats = Vec::with_capacity(joints.len());
    for (j, n) in joints.iter().enumerate() {
        let i = n.index();
        let g = global
            .get(i)
            .copied()
            .flatten()
            .ok_or_else(|| content(format!("node {i}: its transform cannot be resolved")))?;
        let name = n.name().unwrap_or("");
        file_joints.insert(name.to_owned(), Vec3::new(g[(0, 3)], g[(1, 3)], g[(2, 3)]));
        joint_mano.push(mano_joint_of(name));
        skin_mats.push(g * ibm[j]);
    }
    if let Some(missing) = WEBXR_JOINTS.iter().find(|n| !file_joints.contains_key(**n)) {
        return Err(content(format!(
            "skin '{}' has no joint named '{missing}' (a WebXR hand has the 25 joints wrist … pinky-finger-tip)",
            skin.name().unwrap_or("?")
        )));
    }
    Ok(SkinJoints {
        file_joints,
        joint_mano,
        skin_mats,
    })
}

/// The rest position of the WebXR joint `name` (m, file scene frame); the origin if absent.
fn file_joint(file_joints: &BTreeMap<String, Vec3>, name: &str) -> Vec3 {
    file_joints.get(name).copied().unwrap_or_else(Vec3::zeros)
}

/// The hand frame (see the module docs) in the file's scene frame: `p_hand = r · (p − wrist)`.
struct HandFrame {
    /// The `wrist` joint (m, file scene frame): the hand frame's origin.
    wrist: Vec3,
    /// Rows: the hand frame's x, y and z axes in the file scene frame.
    r: Matrix3<f64>,
}

impl HandFrame {
    /// The hand frame of the joints `file_joints` of a `side` hand; an error when the joints
    /// span no frame or the thumb lies on the other side's side.
    fn new(
        file_joints: &BTreeMap<String, Vec3>,
        side: Side,
        file: &str,
    ) -> Result<Self, GltfHandError> {
        let content = content_error(file);
        let fj = |n: &str| file_joint(file_joints, n);
        let wrist = fj("wrist");
        let x = (fj("middle-finger-phalanx-proximal") - wrist).normalize();
        let across = fj("index-finger-phalanx-proximal") - fj("pinky-finger-phalanx-proximal");
        let mut z = x.cross(&across);
        if side == Side::Left {
            z = -z;
        }
        if !(x.iter().all(|c| c.is_finite()) && z.norm() > 1e-6) {
            return Err(content(
                "the wrist, middle, index and pinky joints do not span a hand frame".into(),
            ));
        }
        let z = z.normalize();
        let y = z.cross(&x);
        let frame = Self {
            wrist,
            r: Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]),
        };
        // The thumb opposes towards the palm (−z); the other side's file would put it at +z.
        let thumb_z = frame.to_hand(&fj("thumb-tip")).z;
        if thumb_z > 0.0 {
            let other = if side == Side::Right { "left" } else { "right" };
            return Err(content(format!(
                "the thumb lies on the back of a {side:?} hand; is this a {other} hand?"
            )));
        }
        Ok(frame)
    }

    /// `p` (m, file scene frame) in the hand frame (m).
    fn to_hand(&self, p: &Vec3) -> Vec3 {
        self.r * (p - self.wrist)
    }

    /// `T_hand_file` as a homogeneous matrix.
    fn hand_from_file(&self) -> Matrix4<f64> {
        let mut hand_from_file = Matrix4::identity();
        hand_from_file
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&self.r);
        hand_from_file
            .fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&(-(self.r * self.wrist)));
        hand_from_file
    }
}

/// The triangle primitive's vertex attributes and indices, as the file has them.
struct Primitive {
    /// POSITION (file's mesh frame).
    positions: Vec<[f32; 3]>,
    /// JOINTS_0: skin joint indices.
    vjoints: Vec<[u16; 4]>,
    /// WEIGHTS_0.
    vweights: Vec<[f32; 4]>,
    /// Triangle corners (vertex indices; `0..n` when the primitive has no indices).
    indices: Vec<u32>,
}

/// Reads the first triangle primitive of `mesh` and checks that its attributes agree in
/// length and its indices make whole triangles.
fn read_primitive<'s>(
    mesh: &gltf::Mesh<'_>,
    buffers: &dyn Fn(gltf::Buffer<'_>) -> Option<&'s [u8]>,
    file: &str,
) -> Result<Primitive, GltfHandError> {
    let content = content_error(file);
    let prim = mesh
        .primitives()
        .find(|p| p.mode() == gltf::mesh::Mode::Triangles)
        .ok_or_else(|| content(format!("mesh {}: no triangle primitive", mesh.index())))?;
    let attribute = |semantic: gltf::Semantic, spec: &AccessorSpec| {
        let a = prim
            .get(&semantic)
            .ok_or_else(|| content(format!("primitive without {}", spec.what)))?;
        read_accessor(&a, spec, buffers, file)
    };
    let positions: Vec<[f32; 3]> = attribute(gltf::Semantic::Positions, &POSITIONS)?
        .chunks_exact(3)
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .collect();
    // Integers read exactly (u8/u16 in f64).
    let vjoints: Vec<[u16; 4]> = attribute(gltf::Semantic::Joints(0), &JOINTS_0)?
        .chunks_exact(4)
        .map(|j| [j[0] as u16, j[1] as u16, j[2] as u16, j[3] as u16])
        .collect();
    let vweights: Vec<[f32; 4]> = attribute(gltf::Semantic::Weights(0), &WEIGHTS_0)?
        .chunks_exact(4)
        .map(|w| [w[0] as f32, w[1] as f32, w[2] as f32, w[3] as f32])
        .collect();
    let indices: Vec<u32> = match prim.indices() {
        Some(a) => read_accessor(&a, &INDICES, buffers, file)?
            .into_iter()
            .map(|i| i as u32)
            .collect(),
        None => (0..positions.len() as u32).collect(),
    };
    let nv = positions.len();
    if vjoints.len() != nv || vweights.len() != nv {
        return Err(content(format!(
            "POSITION has {nv} entries but JOINTS_0 {} and WEIGHTS_0 {}",
            vjoints.len(),
            vweights.len()
        )));
    }
    if !indices.len().is_multiple_of(3) {
        return Err(content(format!(
            "{} triangle indices, not a multiple of 3",
            indices.len()
        )));
    }
    Ok(Primitive {
        positions,
        vjoints,
        vweights,
        indices,
    })
}

/// The merged rest vertices and their MANO skin weights.
struct RestVertices {
    /// Each file vertex's merged vertex.
    remap: Vec<u32>,
    /// Merged rest vertices (m, hand frame).
    v_template: Vec<Vec3>,
    /// Each merged vertex's 4 largest MANO weights, renormalised.
    weights: Vec<SkinWeights>,
    /// The largest weight dropped by keeping 4.
    max_dropped_weight: f64,
}

/// Rest vertices as the scene shows them (Σ w G_j IBM_j v), in the hand frame, weights
/// mapped onto MANO; vertices at exactly the same file position are merged.
fn rest_vertices(
    prim: &Primitive,
    skin: &SkinJoints,
    joints: &[gltf::Node<'_>],
    frame: &HandFrame,
    file: &str,
) -> Result<RestVertices, GltfHandError> {
    let content = content_error(file);
    let nv = prim.positions.len();
    let mut merged: BTreeMap<[u32; 3], u32> = BTreeMap::new();
    let mut remap = Vec::with_capacity(nv);
    let mut v_template = Vec::new();
    let mut weights = Vec::new();
    let mut max_dropped_weight: f64 = 0.0;
    for i in 0..nv {
        let p = prim.positions[i];
        if let Some(c) = p.iter().position(|c| !c.is_finite()) {
            return Err(content(format!(
                "POSITION {i}: component {c} is not finite"
            )));
        }
        let key = p.map(f32::to_bits);
        if let Some(&k) = merged.get(&key) {
            remap.push(k);
            continue;
        }
        let (row, skin_m, total) =
            vertex_skin(i, &prim.vjoints[i], &prim.vweights[i], skin, joints, file)?;
        let rest = (skin_m / total)
            .transform_point(&Point3::new(
                f64::from(p[0]),
                f64::from(p[1]),
                f64::from(p[2]),
            ))
            .coords;
        if !rest.iter().all(|c| c.is_finite()) {
            return Err(content(format!(
                "vertex {i}: its rest position is not finite (check the inverse bind \
                 matrices and the joints' node transforms)"
            )));
        }
        let (sw, dropped) =
            top4(&row).ok_or_else(|| content(format!("vertex {i}: no usable skin weight")))?;
        max_dropped_weight = max_dropped_weight.max(dropped);
        let k = v_template.len() as u32;
        merged.insert(key, k);
        remap.push(k);
        v_template.push(frame.to_hand(&rest));
        weights.push(sw);
    }
    Ok(RestVertices {
        remap,
        v_template,
        weights,
        max_dropped_weight,
    })
}

/// Vertex `i`'s skinning from its JOINTS_0 `vjoints` and WEIGHTS_0 `vweights`: its weight
/// on each MANO joint, the weighted sum of its joints' skinning matrices, and the total
/// (positive) weight, which is checked to be positive.
fn vertex_skin(
    i: usize,
    vjoints: &[u16; 4],
    vweights: &[f32; 4],
    skin: &SkinJoints,
    joints: &[gltf::Node<'_>],
    file: &str,
) -> Result<([f64; NUM_JOINTS], Matrix4<f64>, f64), GltfHandError> {
    let content = content_error(file);
    let mut row = [0.0; NUM_JOINTS];
    let mut skin_m = Matrix4::zeros();
    let mut total = 0.0;
    for s in 0..4 {
        let w = f64::from(vweights[s]);
        if !w.is_finite() {
            return Err(content(format!(
                "vertex {i}: WEIGHTS_0 component {s} is not finite"
            )));
        }
        if w <= 0.0 {
            continue;
        }
        let j = usize::from(vjoints[s]);
        let (Some(m), Some(mj)) = (skin.skin_mats.get(j), skin.joint_mano.get(j)) else {
            return Err(content(format!(
                "vertex {i}: JOINTS_0 names joint {j}, the skin has {}",
                joints.len()
            )));
        };
        let mj = mj.ok_or_else(|| {
            content(format!(
                "vertex {i}: skinned to joint '{}', which is not a WebXR hand joint",
                joints.get(j).and_then(|n| n.name()).unwrap_or("?")
            ))
        })?;
        row[mj] += w;
        skin_m += m * w;
        total += w;
    }
    if total <= 0.0 {
        return Err(content(format!("vertex {i}: all its skin weights are 0")));
    }
    Ok((row, skin_m, total))
}

/// The triangles of `indices` over the merged vertices (`remap`, `v_template`, m), and how
/// many were dropped as degenerate (a repeated vertex, or an area near 0).
fn triangles(
    indices: &[u32],
    remap: &[u32],
    v_template: &[Vec3],
    file: &str,
) -> Result<(Vec<[u32; 3]>, usize), GltfHandError> {
    let content = content_error(file);
    let nv = remap.len();
    let mut faces = Vec::with_capacity(indices.len() / 3);
    let mut dropped_faces = 0;
    for (t, tri) in indices.chunks_exact(3).enumerate() {
        let mut f = [0u32; 3];
        for (c, &i) in tri.iter().enumerate() {
            f[c] = *remap.get(i as usize).ok_or_else(|| {
                content(format!(
                    "triangle {t}: index {i} is beyond the {nv} vertices"
                ))
            })?;
        }
        let [a, b, c] = f.map(|i| v_template[i as usize]);
        if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] || (b - a).cross(&(c - a)).norm() < 1e-14 {
            dropped_faces += 1;
            continue;
        }
        faces.push(f);
    }
    Ok((faces, dropped_faces))
}

/// The MANO joints' rest positions, the tips' offsets from their finger's last joint, and
/// the vertex nearest each tip, all in the hand frame (m), from the file's joints.
fn joints_and_tips(
    file_joints: &BTreeMap<String, Vec3>,
    frame: &HandFrame,
    v_template: &[Vec3],
) -> ([Vec3; NUM_JOINTS], [Vec3; 5], [u32; 5]) {
    let fj = |n: &str| file_joint(file_joints, n);
    let mut joints_template = [Vec3::zeros(); NUM_JOINTS];
    for (j, n) in MANO_FROM_WEBXR.iter().enumerate() {
        joints_template[j] = frame.to_hand(&fj(n));
    }
    let mut tip_offsets = [Vec3::zeros(); 5];
    for (t, n) in WEBXR_TIPS.iter().enumerate() {
        tip_offsets[t] = frame.to_hand(&fj(n)) - joints_template[TIP_JOINTS[t]];
    }
    // Fingertip vertices (kept for the model's tip vertex list): the vertex nearest each tip.
    let tips = WEBXR_TIPS.map(|n| {
        let p = frame.to_hand(&fj(n));
        let mut best = (0u32, f64::INFINITY);
        for (i, v) in v_template.iter().enumerate() {
            let d = (v - p).norm();
            if d < best.1 {
                best = (i as u32, d);
            }
        }
        best.0
    });
    (joints_template, tip_offsets, tips)
}

/// The default hand's per-DoF limits, mirrored for a left hand.
pub(super) fn webxr_limits(side: Side) -> JointLimits {
    let mut l = super::default_hand::limits();
    if side == Side::Left {
        for lim in &mut l {
            for a in [0, 2] {
                let (lo, hi) = lim[a];
                lim[a] = (-hi, -lo);
            }
        }
    }
    l
}
