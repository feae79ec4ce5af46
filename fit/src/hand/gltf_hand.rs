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
use super::model::{HandModel, JointLimits, Side, NUM_JOINTS, TIP_JOINTS};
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
    let bytes = read_file_capped(path).map_err(|error| GltfHandError::Io {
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

/// Reads at most [`MAX_GLTF_FILE_BYTES`] of `path` (by its size first, then by what it yields,
/// so a device or FIFO cannot make it read without end).
fn read_file_capped(path: &Path) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let too_big = || {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than the {MAX_GLTF_FILE_BYTES}-byte cap (MAX_GLTF_FILE_BYTES)"),
        )
    };
    let file = std::fs::File::open(path)?;
    if file.metadata()?.len() > MAX_GLTF_FILE_BYTES {
        return Err(too_big());
    }
    let mut bytes = Vec::new();
    file.take(MAX_GLTF_FILE_BYTES + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_GLTF_FILE_BYTES {
        return Err(too_big());
    }
    Ok(bytes)
}

/// Refuses an accessor with more than [`MAX_GLTF_ACCESSOR_COUNT`] elements, naming it.
fn check_count(
    accessor: Option<gltf::Accessor<'_>>,
    what: &str,
    file: &str,
) -> Result<(), GltfHandError> {
    match accessor {
        Some(a) if a.count() > MAX_GLTF_ACCESSOR_COUNT => Err(GltfHandError::Content {
            file: file.to_owned(),
            message: format!(
                "accessor {} ({what}): {} elements, more than the cap of \
                 {MAX_GLTF_ACCESSOR_COUNT} (MAX_GLTF_ACCESSOR_COUNT)",
                a.index(),
                a.count()
            ),
        }),
        _ => Ok(()),
    }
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

/// Loads a WebXR glTF hand from bytes; `file` names it in errors.
///
/// # Errors
/// As [`load_gltf_hand_file`].
pub fn load_gltf_hand(
    bytes: &[u8],
    side: Side,
    file: &str,
) -> Result<(HandModel, GltfHandReport), GltfHandError> {
    let content = |message: String| GltfHandError::Content {
        file: file.to_owned(),
        message,
    };
    let format = |message: String| GltfHandError::Format {
        file: file.to_owned(),
        message,
    };
    // gltf-json 1.4.1's validator indexes `accessors` with a primitive's POSITION accessor
    // before checking that index: an out-of-range index panics (found by fuzz_mesh). Parse
    // without validation, check every primitive's attribute accessors exist, then validate;
    // and contain any other panic of the validator, so a bad file is an error, never a panic.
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
    let doc = gltf::Gltf {
        document,
        blob: blob_bytes,
    };
    let blob = doc.blob.as_deref();
    let buffers = |b: gltf::Buffer<'_>| match b.source() {
        gltf::buffer::Source::Bin => blob,
        gltf::buffer::Source::Uri(_) => None,
    };

    // Global node transforms of the default scene (or every root when there is none).
    let nodes: Vec<gltf::Node<'_>> = doc.nodes().collect();
    let mut parent = vec![None; nodes.len()];
    for n in &nodes {
        for c in n.children() {
            if let Some(p) = parent.get_mut(c.index()) {
                *p = Some(n.index());
            }
        }
    }
    let global = global_transforms(&nodes, &parent);
    let global_of = |i: usize| -> Result<Matrix4<f64>, GltfHandError> {
        global
            .get(i)
            .copied()
            .flatten()
            .ok_or_else(|| content(format!("node {i}: its transform cannot be resolved")))
    };

    // The skinned mesh node.
    let mesh_node = nodes
        .iter()
        .find(|n| n.mesh().is_some() && n.skin().is_some())
        .ok_or_else(|| content("no node with a skinned mesh".into()))?;
    let (Some(mesh), Some(skin)) = (mesh_node.mesh(), mesh_node.skin()) else {
        return Err(content("no node with a skinned mesh".into()));
    };
    let joints: Vec<gltf::Node<'_>> = skin.joints().collect();
    check_count(skin.inverse_bind_matrices(), "inverse bind matrices", file)?;
    let ibm: Vec<Matrix4<f64>> = match skin.reader(buffers).read_inverse_bind_matrices() {
        Some(it) => it.map(mat4).collect(),
        None => vec![Matrix4::identity(); joints.len()],
    };
    if ibm.len() != joints.len() {
        return Err(content(format!(
            "skin '{}': {} inverse bind matrices for {} joints",
            skin.name().unwrap_or("?"),
            ibm.len(),
            joints.len()
        )));
    }
    let mut file_joints = BTreeMap::new();
    let mut joint_mano = Vec::with_capacity(joints.len());
    let mut skin_mats = Vec::with_capacity(joints.len());
    for (j, n) in joints.iter().enumerate() {
        let g = global_of(n.index())?;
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
    let fj = |n: &str| file_joints.get(n).copied().unwrap_or_else(Vec3::zeros);

    // The hand frame (see the module docs).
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
    let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let to_hand = |p: &Vec3| r * (p - wrist);
    // The thumb opposes towards the palm (−z); the other side's file would put it at +z.
    let thumb_z = to_hand(&fj("thumb-tip")).z;
    if thumb_z > 0.0 {
        let other = if side == Side::Right { "left" } else { "right" };
        return Err(content(format!(
            "the thumb lies on the back of a {side:?} hand; is this a {other} hand?"
        )));
    }
    let mut hand_from_file = Matrix4::identity();
    hand_from_file.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    hand_from_file
        .fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&(-(r * wrist)));

    // The primitive: positions, joints, weights, triangles.
    let prim = mesh
        .primitives()
        .find(|p| p.mode() == gltf::mesh::Mode::Triangles)
        .ok_or_else(|| content(format!("mesh {}: no triangle primitive", mesh.index())))?;
    for (semantic, what) in [
        (gltf::Semantic::Positions, "POSITION"),
        (gltf::Semantic::Joints(0), "JOINTS_0"),
        (gltf::Semantic::Weights(0), "WEIGHTS_0"),
    ] {
        check_count(prim.get(&semantic), what, file)?;
    }
    check_count(prim.indices(), "indices", file)?;
    let reader = prim.reader(buffers);
    let positions: Vec<[f32; 3]> = reader
        .read_positions()
        .ok_or_else(|| content("primitive without POSITION".into()))?
        .collect();
    let vjoints: Vec<[u16; 4]> = reader
        .read_joints(0)
        .ok_or_else(|| content("primitive without JOINTS_0".into()))?
        .into_u16()
        .collect();
    let vweights: Vec<[f32; 4]> = reader
        .read_weights(0)
        .ok_or_else(|| content("primitive without WEIGHTS_0".into()))?
        .into_f32()
        .collect();
    let indices: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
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

    // Rest vertices as the scene shows them (Σ w G_j IBM_j v), weights mapped onto MANO.
    let mut merged: BTreeMap<[u32; 3], u32> = BTreeMap::new();
    let mut remap = Vec::with_capacity(nv);
    let mut v_template = Vec::new();
    let mut weights = Vec::new();
    let mut max_dropped_weight: f64 = 0.0;
    for i in 0..nv {
        let p = positions[i];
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
        let mut row = [0.0; NUM_JOINTS];
        let mut skin_m = Matrix4::zeros();
        let mut total = 0.0;
        for s in 0..4 {
            let w = f64::from(vweights[i][s]);
            if w <= 0.0 {
                continue;
            }
            let j = usize::from(vjoints[i][s]);
            let (Some(m), Some(mj)) = (skin_mats.get(j), joint_mano.get(j)) else {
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
        let rest = (skin_m / total)
            .transform_point(&Point3::new(
                f64::from(p[0]),
                f64::from(p[1]),
                f64::from(p[2]),
            ))
            .coords;
        let (sw, dropped) =
            top4(&row).ok_or_else(|| content(format!("vertex {i}: no usable skin weight")))?;
        max_dropped_weight = max_dropped_weight.max(dropped);
        let k = v_template.len() as u32;
        merged.insert(key, k);
        remap.push(k);
        v_template.push(to_hand(&rest));
        weights.push(sw);
    }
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
    // A mirror in the file frame would turn the faces inside out; keep them counter-clockwise
    // from outside as the file has them (a rotation here, never a reflection).

    let mut joints_template = [Vec3::zeros(); NUM_JOINTS];
    for (j, n) in MANO_FROM_WEBXR.iter().enumerate() {
        joints_template[j] = to_hand(&fj(n));
    }
    let mut tip_offsets = [Vec3::zeros(); 5];
    for (t, n) in WEBXR_TIPS.iter().enumerate() {
        tip_offsets[t] = to_hand(&fj(n)) - joints_template[TIP_JOINTS[t]];
    }
    // Fingertip vertices (kept for the model's tip vertex list): the vertex nearest each tip.
    let tips = WEBXR_TIPS.map(|n| {
        let p = to_hand(&fj(n));
        let mut best = (0u32, f64::INFINITY);
        for (i, v) in v_template.iter().enumerate() {
            let d = (v - p).norm();
            if d < best.1 {
                best = (i as u32, d);
            }
        }
        best.0
    });
    let no_association = faces
        .iter()
        .map(|f| f.iter().map(|&i| v_template[i as usize].x).sum::<f64>() / 3.0 < 0.0)
        .collect();
    let report = GltfHandReport {
        file_vertices: nv,
        vertices: v_template.len(),
        faces: faces.len(),
        dropped_faces,
        max_dropped_weight,
        hand_from_file,
        file_joints,
    };
    let model = HandModel {
        side,
        v_template,
        faces,
        weights,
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

/// The default hand's per-DoF limits, mirrored for a left hand.
fn webxr_limits(side: Side) -> JointLimits {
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
