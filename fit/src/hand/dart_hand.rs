//! DART's hand model (Schmidt, Newcombe and Fox 2014; `models/leftHand` of tschmidt23/dart,
//! BSD), read from its XML and mapped onto MANO's 16-joint tree and DexYCB's 21 keypoints, so
//! that the sim can render a second hand the tracker was not built from, posed by the same 51
//! parameters.
//!
//! **The file** (`version="1"`, as DART's own `dart_io.cpp` and `host_only_model.cpp` read
//! it): a tree of `<frame>`s, each `T_parent_frame = Trans(position) · Rz(oz) Ry(oy) Rx(ox)`
//! (orientation in radians) at joint angle 0; `<geom>`s attached to a frame at
//! `T_frame · Trans(t) · Rz(rz) Ry(ry) Rx(rx) · diag(sx, sy, sz)` of a unit primitive: a sphere
//! (radius 1, centred), a cylinder (radius 1 from z = 0 to z = 1), a cube (side 1, centred),
//! or a mesh file (its vertices as they are). `<param>`s are ignored: the hand's attributes are
//! literal numbers. Lengths are metres.
//!
//! **Mapping** (DART frame → MANO joint): `<Finger> A/A` and `<Finger> F/E 1` (one point: the
//! MCP, or the thumb's CMC) → the finger's first joint; `F/E 2` → its second (PIP; thumb MCP);
//! `F/E 3` → its third (DIP; thumb IP); the root's geometry (the palm) → the wrist, 0. Each
//! geometry is skinned rigidly to its frame's joint. A fingertip keypoint is the far end of
//! its last frame's geometry along that frame's bone direction (the skin at the tip, as
//! MANO's tip vertices are); joint keypoints are DART's own frame origins, the joint centres.
//!
//! **Hand frame**, as for every [`HandModel`]: origin at DART's root (the wrist, at the base
//! of the palm), x towards the middle finger's MCP, y towards the thumb for a right hand
//! (away from it for a left hand), z out of the back of the hand (DART's +z: its fingers
//! flex towards −z). The file holds a left hand; the right hand is its mirror image through
//! DART's x = 0 plane (DART itself has no mirroring).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Translation3, UnitQuaternion};

use super::gltf_hand::{read_file_capped, webxr_limits};
use super::model::{HandModel, Side, SkinWeights, NUM_JOINTS, TIP_JOINTS};
use crate::math::Vec3;
use crate::mesh::shapes::{box_mesh, cylinder_mesh, ellipsoid_mesh};
use crate::mesh::{load_mesh_from_bytes, MeshFormat, MeshUnits};

/// Largest DART model file (and mesh file) read: 16 MiB (the hand's XML is 12 KB, its palm
/// mesh 24 KB). A larger file is refused by its size before it is read.
pub const MAX_DART_FILE_BYTES: u64 = 16 << 20;

/// Most frames and geometries a model may hold (the hand has 20 frames, 70 geometries).
const MAX_DART_ITEMS: usize = 4096;

/// Why a DART hand could not be loaded. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum DartHandError {
    /// A file could not be read.
    #[error("{file}: cannot read DART hand model: {error}")]
    Io {
        /// The file.
        file: String,
        /// The IO error.
        #[source]
        error: std::io::Error,
    },
    /// Not well-formed XML.
    #[error("{file}: not a DART model (XML): {message}")]
    Format {
        /// The file.
        file: String,
        /// What the parser said.
        message: String,
    },
    /// Well-formed XML that is not a usable DART hand.
    #[error("{file}: {message}")]
    Content {
        /// The file.
        file: String,
        /// What is missing or wrong (names the frame, geometry or attribute).
        message: String,
    },
}

/// What the loader found.
#[derive(Debug, Clone)]
pub struct DartHandReport {
    /// Every frame's origin at joint angle 0 (m, the file's model frame, the left hand as the
    /// file holds it), by joint name.
    pub file_joints: BTreeMap<String, Vec3>,
    /// `T_hand_file`: the map from the file's model frame into the hand frame (a reflection
    /// for the right hand).
    pub hand_from_file: Matrix4<f64>,
    /// Geometries read (spheres, cylinders, cubes, meshes).
    pub geoms: usize,
    /// Vertices and triangles of the model.
    pub vertices: usize,
    /// See `vertices`.
    pub faces: usize,
}

/// The MANO joint of a DART frame name, by finger: index 1, middle 4, pinky 7, ring 10,
/// thumb 13.
fn mano_joint_of(frame: &str) -> Option<usize> {
    let (finger, joint) = frame.split_once(' ')?;
    let base = match finger {
        "Index" => 1,
        "Middle" => 4,
        "Pinky" => 7,
        "Ring" => 10,
        "Thumb" => 13,
        _ => return None,
    };
    match joint {
        "A/A" | "F/E 1" => Some(base),
        "F/E 2" => Some(base + 1),
        "F/E 3" => Some(base + 2),
        _ => None,
    }
}

/// Geometry of one frame, in the file's model frame.
struct Piece {
    vertices: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
    joint: usize,
    /// The frame's name (empty for the root).
    frame: String,
}

struct Reader<'a> {
    file: &'a str,
    dir: Option<&'a Path>,
    joints: BTreeMap<String, Vec3>,
    /// Per frame name: its rest transform (model frame).
    frames: BTreeMap<String, Isometry3<f64>>,
    pieces: Vec<Piece>,
    items: usize,
}

impl Reader<'_> {
    fn content(&self, message: String) -> DartHandError {
        DartHandError::Content {
            file: self.file.to_owned(),
            message,
        }
    }

    fn num(
        &self,
        node: roxmltree::Node<'_, '_>,
        attr: &str,
        what: &str,
    ) -> Result<f64, DartHandError> {
        let text = node
            .attribute(attr)
            .ok_or_else(|| self.content(format!("{what}: no attribute {attr}")))?;
        match text.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.content(format!(
                "{what}: attribute {attr} = {text:?} is not a finite number"
            ))),
        }
    }

    fn vec3(
        &self,
        node: roxmltree::Node<'_, '_>,
        names: [&str; 3],
        what: &str,
    ) -> Result<Vec3, DartHandError> {
        Ok(Vec3::new(
            self.num(node, names[0], what)?,
            self.num(node, names[1], what)?,
            self.num(node, names[2], what)?,
        ))
    }

    /// `Trans(p) · Rz(o.z) Ry(o.y) Rx(o.x)`.
    fn transform(p: Vec3, o: Vec3) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(p),
            UnitQuaternion::from_euler_angles(o.x, o.y, o.z),
        )
    }

    fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
        node.children().find(|c| c.has_tag_name(name))
    }

    /// Reads `node`'s geometries and child frames; `t` is its rest transform, `joint` the
    /// MANO joint its geometry moves with.
    fn frame(
        &mut self,
        node: roxmltree::Node<'_, '_>,
        name: &str,
        t: &Isometry3<f64>,
        joint: usize,
    ) -> Result<(), DartHandError> {
        for c in node.children().filter(roxmltree::Node::is_element) {
            self.items += 1;
            if self.items > MAX_DART_ITEMS {
                return Err(self.content(format!(
                    "more than {MAX_DART_ITEMS} frames and geometries (MAX_DART_ITEMS)"
                )));
            }
            match c.tag_name().name() {
                "geom" => self.geom(c, name, t, joint)?,
                "frame" => {
                    let child = c.attribute("jointName").unwrap_or("").to_owned();
                    let what = format!("frame {child:?}");
                    if child.is_empty() {
                        return Err(self.content("a frame without a jointName".into()));
                    }
                    if self.frames.contains_key(&child) {
                        return Err(self.content(format!("{what} appears twice")));
                    }
                    let pos = Self::child(c, "position")
                        .ok_or_else(|| self.content(format!("{what}: no <position>")))?;
                    let ori = Self::child(c, "orientation")
                        .ok_or_else(|| self.content(format!("{what}: no <orientation>")))?;
                    let p = self.vec3(pos, ["x", "y", "z"], &format!("{what} <position>"))?;
                    let o = self.vec3(ori, ["x", "y", "z"], &format!("{what} <orientation>"))?;
                    let tc = t * Self::transform(p, o);
                    let origin = tc.translation.vector;
                    self.joints.insert(child.clone(), origin);
                    self.frames.insert(child.clone(), tc);
                    let j = mano_joint_of(&child).unwrap_or(joint);
                    self.frame(c, &child, &tc, j)?;
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn geom(
        &mut self,
        node: roxmltree::Node<'_, '_>,
        frame: &str,
        t: &Isometry3<f64>,
        joint: usize,
    ) -> Result<(), DartHandError> {
        let kind = node.attribute("type").unwrap_or("");
        let what = format!("geom {kind:?} of frame {frame:?}");
        let s = self.vec3(node, ["sx", "sy", "sz"], &what)?;
        let tr = self.vec3(node, ["tx", "ty", "tz"], &what)?;
        let r = self.vec3(node, ["rx", "ry", "rz"], &what)?;
        if s.iter().any(|v| *v <= 0.0 || *v > 10.0) {
            return Err(self.content(format!("{what}: scale {s:?} is outside (0, 10] m")));
        }
        let unit = match kind {
            "sphere" => ellipsoid_mesh(Vec3::repeat(1.0), 1),
            "cylinder" => {
                let c = cylinder_mesh(1.0, 1.0, 12, 1);
                // Centred on the origin: DART's runs from z = 0 to 1.
                let v: Vec<Vec3> = c.vertices().iter().map(|v| v + Vec3::z() * 0.5).collect();
                crate::mesh::Mesh::new(v, c.faces().to_vec(), "dart:cylinder")
                    .map_err(|e| self.content(format!("{what}: {e}")))?
            }
            "cube" => box_mesh(Vec3::repeat(1.0), 0.5),
            "mesh" => {
                let file = node
                    .attribute("meshFile")
                    .ok_or_else(|| self.content(format!("{what}: no meshFile")))?;
                let dir = self.dir.ok_or_else(|| {
                    self.content(format!("{what}: a mesh file needs the model's folder"))
                })?;
                if file.contains("..") || Path::new(file).is_absolute() {
                    return Err(self.content(format!(
                        "{what}: meshFile {file:?} must name a file in the model's folder"
                    )));
                }
                let path = dir.join(file);
                let bytes = read_file_capped(
                    &path,
                    MAX_DART_FILE_BYTES,
                    "MAX_DART_FILE_BYTES",
                    "the DART mesh file",
                )
                .map_err(|error| DartHandError::Io {
                    file: path.display().to_string(),
                    error,
                })?;
                let format = MeshFormat::from_path(&path).unwrap_or(MeshFormat::Obj);
                load_mesh_from_bytes(
                    &bytes,
                    format,
                    MeshUnits::Metres,
                    &path.display().to_string(),
                )
                .map_err(|e| self.content(format!("{what}: {e}")))?
            }
            other => {
                return Err(self.content(format!(
                    "{what}: unknown type {other:?} (sphere, cylinder, cube or mesh)"
                )))
            }
        };
        let g = t * Self::transform(tr, r);
        let vertices = unit
            .vertices()
            .iter()
            .map(|v| (g * Point3::from(v.component_mul(&s))).coords)
            .collect();
        self.pieces.push(Piece {
            vertices,
            faces: unit.faces().to_vec(),
            joint,
            frame: frame.to_owned(),
        });
        Ok(())
    }
}

/// Loads DART's hand from its model file `path` (`leftHand.xml`; its mesh files are read
/// from the same folder) as the `side` hand: the file's left hand, or its mirror image.
///
/// # Errors
/// An unreadable file, malformed XML, or a model without the hand's 20 finger frames (each
/// message names the file, and the frame or attribute at fault).
pub fn load_dart_hand_file(
    path: &Path,
    side: Side,
) -> Result<(HandModel, DartHandReport), DartHandError> {
    let name = path.display().to_string();
    let bytes = read_file_capped(
        path,
        MAX_DART_FILE_BYTES,
        "MAX_DART_FILE_BYTES",
        "the DART model file",
    )
    .map_err(|error| DartHandError::Io {
        file: name.clone(),
        error,
    })?;
    let text = std::str::from_utf8(&bytes).map_err(|e| DartHandError::Format {
        file: name.clone(),
        message: format!("not UTF-8: {e}"),
    })?;
    load_dart_hand(text, path.parent(), side, &name)
}

/// [`load_dart_hand_file`] from the file's text; `dir` is the folder mesh files are read
/// from (`None`: a model that names one is refused), `name` names the file in errors.
///
/// # Errors
/// As [`load_dart_hand_file`].
pub fn load_dart_hand(
    text: &str,
    dir: Option<&Path>,
    side: Side,
    name: &str,
) -> Result<(HandModel, DartHandReport), DartHandError> {
    let doc = roxmltree::Document::parse(text).map_err(|e| DartHandError::Format {
        file: name.to_owned(),
        message: e.to_string(),
    })?;
    let root = doc.root_element();
    let mut r = Reader {
        file: name,
        dir,
        joints: BTreeMap::new(),
        frames: BTreeMap::new(),
        pieces: Vec::new(),
        items: 0,
    };
    if !root.has_tag_name("model") {
        return Err(r.content(format!(
            "the root element is <{}>, not <model>",
            root.tag_name().name()
        )));
    }
    r.frame(root, "", &Isometry3::identity(), 0)?;
    let (file_joints, file_tips) = file_keypoints(&r)?;
    // The hand frame. A right hand mirrors the file's x first.
    let mirror = if side == Side::Right {
        Matrix3::from_diagonal(&Vec3::new(-1.0, 1.0, 1.0))
    } else {
        Matrix3::identity()
    };
    let wrist = Vec3::zeros();
    let x = (mirror * (file_joints[4] - wrist)).normalize();
    let y = Vec3::z().cross(&x).normalize();
    let z = x.cross(&y);
    let rot = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]) * mirror;
    if !(rot.iter().all(|v| v.is_finite())) {
        return Err(r.content("the middle finger's MCP is at the wrist".into()));
    }
    let to_hand = |p: &Vec3| rot * (p - wrist);
    let mut hand_from_file = Matrix4::identity();
    hand_from_file.fixed_view_mut::<3, 3>(0, 0).copy_from(&rot);
    hand_from_file
        .fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&(-(rot * wrist)));
    let mut v_template = Vec::new();
    let mut faces = Vec::new();
    let mut weights = Vec::new();
    for p in &r.pieces {
        let base =
            u32::try_from(v_template.len()).map_err(|_| r.content("too many vertices".into()))?;
        v_template.extend(p.vertices.iter().map(to_hand));
        weights.extend(std::iter::repeat_n(
            SkinWeights {
                joints: [u8::try_from(p.joint).unwrap_or(0), 0, 0, 0],
                weights: [1.0, 0.0, 0.0, 0.0],
            },
            p.vertices.len(),
        ));
        for f in &p.faces {
            let f = [f[0] + base, f[1] + base, f[2] + base];
            // A reflection turns the winding inside out.
            faces.push(if side == Side::Right {
                [f[0], f[2], f[1]]
            } else {
                f
            });
        }
    }
    let joints_template: [Vec3; NUM_JOINTS] = std::array::from_fn(|j| to_hand(&file_joints[j]));
    let tips_hand: [Vec3; 5] = std::array::from_fn(|t| to_hand(&file_tips[t]));
    // Tip vertices: the vertex nearest each tip keypoint.
    let tips: [u32; 5] = std::array::from_fn(|t| {
        v_template
            .iter()
            .enumerate()
            .min_by(|a, b| {
                (a.1 - tips_hand[t])
                    .norm()
                    .total_cmp(&(b.1 - tips_hand[t]).norm())
            })
            .map_or(0, |(i, _)| u32::try_from(i).unwrap_or(0))
    });
    let tip_offsets: [Vec3; 5] =
        std::array::from_fn(|t| tips_hand[t] - joints_template[TIP_JOINTS[t]]);
    let report = DartHandReport {
        file_joints: r.joints.clone(),
        hand_from_file,
        geoms: r.pieces.len(),
        vertices: v_template.len(),
        faces: faces.len(),
    };
    let no_association = vec![false; faces.len()];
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

/// The 15 finger joints (each at its frame's origin, the A/A frame for the first) and the 5
/// fingertips (the far end of the last frame's geometry along its bone), in the file's frame.
fn file_keypoints(r: &Reader<'_>) -> Result<([Vec3; NUM_JOINTS], [Vec3; 5]), DartHandError> {
    // The 15 finger joints, each at its frame's origin (the A/A frame for the first).
    let mut file_joints = [Vec3::zeros(); NUM_JOINTS];
    for finger in ["Index", "Middle", "Pinky", "Ring", "Thumb"] {
        for frame in ["A/A", "F/E 2", "F/E 3"] {
            let full = format!("{finger} {frame}");
            let j = mano_joint_of(&full).unwrap_or(0);
            file_joints[j] = *r
                .joints
                .get(&full)
                .ok_or_else(|| r.content(format!("no frame {full:?} (MANO joint {j})")))?;
        }
        let fe1 = format!("{finger} F/E 1");
        if !r.joints.contains_key(&fe1) {
            return Err(r.content(format!("no frame {fe1:?}")));
        }
    }
    // Fingertips: the far end of the last frame's geometry along its bone (the frame's y, the
    // direction from the joint before it).
    let mut file_tips = [Vec3::zeros(); 5];
    for (t, finger) in ["Thumb", "Index", "Middle", "Ring", "Pinky"]
        .iter()
        .enumerate()
    {
        let last = format!("{finger} F/E 3");
        let origin = file_joints[TIP_JOINTS[t]];
        let before = file_joints[TIP_JOINTS[t] - 1];
        let dir = (origin - before).normalize();
        let far = r
            .pieces
            .iter()
            .filter(|p| p.frame == last)
            .flat_map(|p| p.vertices.iter())
            .map(|v| (v - origin).dot(&dir))
            .fold(f64::NAN, f64::max);
        if !far.is_finite() || far <= 0.0 {
            return Err(r.content(format!("frame {last:?} has no geometry past its joint")));
        }
        file_tips[t] = origin + dir * far;
    }
    Ok((file_joints, file_tips))
}
