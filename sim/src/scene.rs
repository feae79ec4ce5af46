//! The sim scene, defined once: which hand (the tracker's own model or the WebXR hand from the
//! data folder, its size and side), which objects (built-in shapes or the YCB scans), the
//! scripted grasp, the built-in 8-camera rig ([`dexrig_rig::cameras::sim_cameras`]), the truth
//! per frame slot, and each camera's noise-free render. The sim capture source
//! (`dexrig_capture::sim::SimSource`), the benchmarks and the tests all build it from here.
//! Units: metres; poses `T_world_x`.

use dexrig_fit::camera::Camera;
use dexrig_fit::hand::{default_hand, HandModel, ShapedHand, Side};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::mesh::Mesh;
use dexrig_fit::render::{render_depth, DepthImage, RenderItem};
use dexrig_fit::sdf::MeshSdf;

use crate::grasp::{forearm_mesh, grasp_script_at, hand_with_forearm, GraspScript, GRASP_FRAMES};
use crate::placement::{Keepout, Placed, Placement, TableObject};
use crate::synth::{table_mesh, table_pose};

pub use dexrig_rig::cameras::{sim_cameras, sim_serial};

/// Which hand the sim renders.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimHand {
    /// The built-in default hand (the model the tracker fits by default).
    Default,
    /// The WebXR generic hand (`hand/webxr_generic_hand_{left,right}.glb` in the data folder),
    /// another shape than the tracker's.
    Webxr,
    /// DART's hand model (`hand/dart_leftHand/leftHand.xml` in the data folder, BSD): spheres
    /// and cylinders on a palm mesh, a third shape; its left hand mirrored for the right.
    Dart,
}

impl SimHand {
    /// `default` or `webxr`.
    pub fn name(self) -> &'static str {
        match self {
            SimHand::Default => "default",
            SimHand::Webxr => "webxr",
            SimHand::Dart => "dart",
        }
    }

    /// From `default`, `webxr` or `dart`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "default" => Some(SimHand::Default),
            "webxr" => Some(SimHand::Webxr),
            "dart" => Some(SimHand::Dart),
            _ => None,
        }
    }
}

/// Which objects the sim puts on the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimObjects {
    /// The built-in cylinder (the grasped can) alone.
    Builtin,
    /// The YCB scans: `002_master_chef_can` (grasped), `003_cracker_box` standing and
    /// `035_power_drill` lying on the table (from the data folder's `ycb/`).
    Ycb,
}

/// What the sim scene holds: hand model, size and side, and objects.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSpec {
    /// The rendered hand.
    pub hand: SimHand,
    /// The rendered hand's size (0.8–1.2), about its wrist.
    pub hand_scale: f64,
    /// Right or left hand (a left hand does the mirror image of the grasp).
    pub side: Side,
    /// The objects.
    pub objects: SimObjects,
    /// After the handover the hand leaves every view for 1 s (the can back on the table),
    /// then the grasp starts again: the loop is 11 s, and the hand must be found again.
    pub hand_leaves: bool,
}

/// Frames of the 1 s in which the hand is away ([`SceneSpec::hand_leaves`]).
pub const HAND_AWAY_FRAMES: usize = 30;

impl Default for SceneSpec {
    /// The original scene: the default right hand, scale 1, the built-in can.
    fn default() -> Self {
        Self {
            hand: SimHand::Default,
            hand_scale: 1.0,
            side: Side::Right,
            objects: SimObjects::Builtin,
            hand_leaves: false,
        }
    }
}

/// The YCB object names the sim uses, in scene order (grasped can first), and where each
/// stands: `(name, x, y, rotation about world z in degrees, built-in stand-in)`.
pub const SIM_YCB_OBJECTS: [(&str, f64, f64, f64, &str); 3] = [
    ("002_master_chef_can", 0.0, 0.0, 0.0, "cylinder"),
    ("003_cracker_box", 0.13, -0.17, 25.0, "box"),
    ("035_power_drill", 0.15, 0.17, -40.0, "sphere"),
];

/// The data folder: `$DEXRIG_DATA`, else `../shared/data` beside the working directory, else
/// beside this source tree. `None` when none exists.
pub fn data_dir() -> Option<std::path::PathBuf> {
    if let Some(d) = std::env::var_os("DEXRIG_DATA") {
        return Some(std::path::PathBuf::from(d));
    }
    let candidates = [
        std::path::PathBuf::from("../shared/data"),
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
    ];
    candidates.into_iter().find(|d| d.is_dir())
}

/// One object of the scene.
pub struct SceneObject {
    /// Name (the YCB name, or the built-in shape's).
    pub name: String,
    /// The mesh (object frame, m).
    pub mesh: Mesh,
    /// Where the mesh came from (a file path, or `builtin:<shape>`).
    pub source: String,
    /// `T_world_object` at rest on the table (the grasped can moves with the script).
    pub rest: Pose,
}

/// The scripted grasp scene every sim camera renders: a hand with a forearm closing on a can
/// on the table, looping every 10 s, with up to two more objects standing by, seen by the 8
/// cameras of [`sim_cameras`]. Shared by [`SimSource`], the benchmarks and `bench accuracy`.
pub struct SimScene {
    cameras: Vec<Camera>,
    model: HandModel,
    shaped: ShapedHand,
    objects: Vec<SceneObject>,
    arm: Mesh,
    table: Mesh,
    script: GraspScript,
    spec: SceneSpec,
    placement: Placement,
    placed: Vec<Placed>,
}

/// Loads a YCB scan, standing it on the table at `(x, y)` turned by `deg` about world z.
fn ycb_object(
    dir: &std::path::Path,
    name: &str,
    x: f64,
    y: f64,
    deg: f64,
) -> Result<SceneObject, SceneError> {
    let path = dir.join("ycb").join(format!("{name}.obj"));
    let (mesh, _) =
        dexrig_fit::mesh::load_mesh_repaired(&path, dexrig_fit::mesh::MeshUnits::Metres)?;
    let (lo, _) = mesh.bounds();
    let rest = Pose::translation(x, y, -lo.z) * Pose::rotation(Vec3::z() * deg.to_radians());
    Ok(SceneObject {
        name: name.to_owned(),
        mesh,
        source: path.display().to_string(),
        rest,
    })
}

/// Why a sim scene did not build.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The hand scale is outside the sizes of subjects' hands.
    #[error("--hand-scale {0}: use 0.8 to 1.2 (a subject's hand size)")]
    HandScale(f64),
    /// The WebXR hand was asked for and there is no data folder.
    #[error("--hand-model webxr or dart: no data folder ($DEXRIG_DATA or ../shared/data) with hand/webxr_generic_hand_*.glb or hand/dart_leftHand/leftHand.xml")]
    NoDataFolder,
    /// The WebXR hand file did not load (the error names it).
    #[error(transparent)]
    Hand(#[from] dexrig_fit::hand::GltfHandError),
    /// The DART hand model did not load (the error names the file).
    #[error(transparent)]
    DartHand(#[from] dexrig_fit::hand::DartHandError),
    /// A YCB scan exists but did not load (the error names it).
    #[error(transparent)]
    Mesh(#[from] dexrig_fit::mesh::MeshError),
    /// No built-in shape of that name.
    #[error("no built-in {0}")]
    NoBuiltin(String),
    /// The grasped object's BVH did not build.
    #[error(transparent)]
    Bvh(#[from] dexrig_fit::sdf::SdfError),
}

impl SimScene {
    /// The original scene ([`SceneSpec::default`]).
    ///
    /// # Errors
    /// A missing built-in mesh or a failed BVH build.
    pub fn new() -> Result<Self, SceneError> {
        Self::with_spec(&SceneSpec::default())
    }

    /// Builds the scene of `spec` (the grasp script needs the can's BVH: tens of ms). YCB
    /// objects that are not in the data folder ([`data_dir`]) are replaced by the built-in
    /// shapes, and [`SimScene::object_sources`] says so.
    ///
    /// # Errors
    /// A hand scale outside 0.8–1.2, a WebXR hand file that is missing or invalid (named), a
    /// YCB file that exists but does not load (named), or a failed BVH build.
    pub fn with_spec(spec: &SceneSpec) -> Result<Self, SceneError> {
        Self::with_placement(spec, Placement::default())
    }

    /// Like [`SimScene::with_spec`], the table objects (every object but the grasped can)
    /// placed by `placement` ([`crate::placement::place`]): upright (the scene's own poses,
    /// the same as [`SimScene::with_spec`]), resting or random, seeded. The truth
    /// ([`SimScene::object_poses`]) is the placed poses.
    ///
    /// # Errors
    /// As [`SimScene::with_spec`].
    pub fn with_placement(spec: &SceneSpec, placement: Placement) -> Result<Self, SceneError> {
        if !(spec.hand_scale.is_finite() && (0.8..=1.2).contains(&spec.hand_scale)) {
            return Err(SceneError::HandScale(spec.hand_scale));
        }
        let base = match spec.hand {
            SimHand::Default => default_hand(spec.side),
            SimHand::Webxr => {
                let side = if spec.side == Side::Left {
                    "left"
                } else {
                    "right"
                };
                let dir = data_dir().ok_or(SceneError::NoDataFolder)?;
                let path = dir
                    .join("hand")
                    .join(format!("webxr_generic_hand_{side}.glb"));
                dexrig_fit::hand::load_gltf_hand_file(&path, spec.side)?.0
            }
            SimHand::Dart => {
                let dir = data_dir().ok_or(SceneError::NoDataFolder)?;
                let path = dir.join("hand").join("dart_leftHand").join("leftHand.xml");
                dexrig_fit::hand::load_dart_hand_file(&path, spec.side)?.0
            }
        };
        let model = if spec.hand_scale == 1.0 {
            base
        } else {
            base.scaled(spec.hand_scale)
        };
        let shaped = model.shaped(&[0.0; 10]);
        let builtin_object =
            |shape: &str, name: &str, rest: Pose| -> Result<SceneObject, SceneError> {
                let mesh = builtin(shape).ok_or_else(|| SceneError::NoBuiltin(shape.to_owned()))?;
                Ok(SceneObject {
                    name: name.to_owned(),
                    mesh,
                    source: format!("builtin:{shape}"),
                    rest,
                })
            };
        let mut objects = Vec::new();
        match spec.objects {
            SimObjects::Builtin => {
                objects.push(builtin_object(
                    "cylinder",
                    "can",
                    Pose::translation(0.0, 0.0, 0.07),
                )?);
            }
            SimObjects::Ycb => {
                let dir = data_dir();
                for (name, x, y, deg, shape) in SIM_YCB_OBJECTS {
                    let path = dir
                        .as_ref()
                        .map(|d| d.join("ycb").join(format!("{name}.obj")));
                    match (&dir, path) {
                        (Some(d), Some(p)) if p.is_file() => {
                            objects.push(ycb_object(d, name, x, y, deg)?);
                        }
                        _ => {
                            let m = builtin(shape)
                                .ok_or_else(|| SceneError::NoBuiltin(shape.to_owned()))?;
                            let (lo, _) = m.bounds();
                            let rest = Pose::translation(x, y, -lo.z)
                                * Pose::rotation(Vec3::z() * deg.to_radians());
                            objects.push(SceneObject {
                                name: name.to_owned(),
                                mesh: m,
                                source: format!(
                                    "builtin:{shape} (no {name}.obj in the data folder)"
                                ),
                                rest,
                            });
                        }
                    }
                }
            }
        }
        let placed = place_table_objects(&mut objects, placement, spec.side)?;
        let can = &objects[0];
        let can_sdf = MeshSdf::new(&can.mesh, &can.name)?;
        let script = grasp_script_at(&model, &shaped, &can_sdf, can.rest, GRASP_FRAMES);
        Ok(Self {
            cameras: sim_cameras(),
            model,
            shaped,
            objects,
            arm: forearm_mesh(),
            table: table_mesh(),
            script,
            spec: spec.clone(),
            placement,
            placed,
        })
    }

    /// How the table objects were placed ([`SimScene::with_placement`]).
    pub fn placement(&self) -> Placement {
        self.placement
    }

    /// How each object was placed, in scene order (the grasped can first, always upright).
    pub fn placed(&self) -> &[Placed] {
        &self.placed
    }

    /// The scene's specification.
    pub fn spec(&self) -> &SceneSpec {
        &self.spec
    }

    /// The rendered hand model (scaled) and its shaped rest state.
    pub fn hand_model(&self) -> (&HandModel, &ShapedHand) {
        (&self.model, &self.shaped)
    }

    /// The objects, in scene order (the grasped can first).
    pub fn objects(&self) -> &[SceneObject] {
        &self.objects
    }

    /// Where each object's mesh came from, in scene order.
    pub fn object_sources(&self) -> Vec<String> {
        self.objects.iter().map(|o| o.source.clone()).collect()
    }

    /// Camera `i` of the rig (indices beyond 8 repeat the ring).
    pub fn camera(&self, i: usize) -> &Camera {
        &self.cameras[i % self.cameras.len()]
    }

    /// Frames of one loop of the scene (30 fps): the 300 of the grasp, plus the second the
    /// hand is away when it leaves.
    pub fn frames(&self) -> usize {
        GRASP_FRAMES
            + if self.spec.hand_leaves {
                HAND_AWAY_FRAMES
            } else {
                0
            }
    }

    /// Whether the hand is in the scene (in view) at `slot`: false while it is away.
    pub fn hand_present(&self, slot: u64) -> bool {
        (slot % self.frames() as u64) < GRASP_FRAMES as u64
    }

    /// The true hand pose and the grasped object's pose (`T_world_object`) at `slot`. While
    /// the hand is away it is 5 m above the table, out of every view.
    pub fn truth(&self, slot: u64) -> (dexrig_fit::hand::HandPose, Pose) {
        let k = (slot % self.frames() as u64) as usize;
        if k >= GRASP_FRAMES {
            let mut away = self.script.hand[0];
            away.trans.z += 5.0;
            return (away, self.script.object[0]);
        }
        (self.script.hand[k], self.script.object[k])
    }

    /// Every object's pose (`T_world_object`) at `slot`, in scene order.
    pub fn object_poses(&self, slot: u64) -> Vec<Pose> {
        let (_, can) = self.truth(slot);
        let mut out = vec![can];
        out.extend(self.objects.iter().skip(1).map(|o| o.rest));
        out
    }

    /// The 21 true hand keypoints at `slot` (m, world): the rendered hand's own joints.
    pub fn keypoints(&self, slot: u64) -> [Vec3; 21] {
        let (hand, _) = self.truth(slot);
        self.model.pose(&self.shaped, &hand).keypoints(&self.model)
    }

    /// Renders exact depth (m) of `slot` for camera `i` into `img` (pose, skin, raster).
    pub fn render(&self, i: usize, slot: u64, img: &mut DepthImage) {
        let (hand, _) = self.truth(slot);
        let poses = self.object_poses(slot);
        let posed = self.model.pose(&self.shaped, &hand);
        let [hand_item, arm_item] =
            hand_with_forearm(&self.model, &self.shaped, &hand, &posed, &self.arm);
        let mut items = vec![hand_item, arm_item];
        for (o, pose) in self.objects.iter().zip(poses) {
            items.push(RenderItem {
                vertices: o.mesh.vertices(),
                faces: o.mesh.faces(),
                pose,
            });
        }
        items.push(RenderItem {
            vertices: self.table.vertices(),
            faces: self.table.faces(),
            pose: table_pose(),
        });
        render_depth(self.camera(i), &items, img);
    }
}

/// Places `objects[1..]` (the table objects; the first, the grasped can, stays) by
/// `placement`, keeping clear of the can at rest and of its path when lifted and handed over
/// (12 cm up, 10 cm along +y, −y for a left hand: [`crate::grasp`]); how each was placed, the
/// can first, with indices of other objects in scene order.
fn place_table_objects(
    objects: &mut [SceneObject],
    placement: Placement,
    side: Side,
) -> Result<Vec<Placed>, SceneError> {
    let Some((can, table)) = objects.split_first_mut() else {
        return Ok(Vec::new());
    };
    let axis = can.rest.translation.vector;
    let radius = can
        .mesh
        .vertices()
        .iter()
        .map(|v| {
            let p = can.rest * nalgebra::Point3::from(*v);
            (p.x - axis.x).hypot(p.y - axis.y)
        })
        .fold(0.0, f64::max);
    let m = if side == Side::Left { -1.0 } else { 1.0 };
    let (lo, _) = can.mesh.bounds();
    let keep = [
        Keepout {
            from: [axis.x, axis.y],
            to: [axis.x, axis.y],
            radius,
            above_z: f64::MIN,
        },
        // Lifted: the hand around it, from a little below the can's lifted bottom.
        Keepout {
            from: [axis.x, axis.y],
            to: [axis.x, axis.y + 0.10 * m],
            radius,
            above_z: (can.rest * nalgebra::Point3::from(lo)).z.max(0.0) + 0.12 - 0.03,
        },
    ];
    let inputs: Vec<TableObject<'_>> = table
        .iter()
        .map(|o| TableObject {
            mesh: &o.mesh,
            upright: o.rest,
        })
        .collect();
    let poses = crate::placement::place(&inputs, &keep, placement)?;
    let mut placed = vec![Placed::Upright];
    for (o, (pose, how)) in table.iter_mut().zip(poses) {
        o.rest = pose;
        placed.push(match how {
            Placed::Touching { index, other } => Placed::Touching {
                index,
                other: other + 1,
            },
            Placed::Leaning {
                index,
                on,
                tilt_rad,
            } => Placed::Leaning {
                index,
                on: on + 1,
                tilt_rad,
            },
            h => h,
        });
    }
    Ok(placed)
}

/// Depth (m) to millimetres with rounding, saturating at 0 and 65535, as the sim publishes it.
pub fn quantise_mm(img: &DepthImage, out: &mut [u16]) {
    for (o, d) in out.iter_mut().zip(&img.data) {
        // d ≥ 0: +0.5 then truncation rounds; `as` saturates at 0 and 65535.
        *o = (f64::from(*d) * 1000.0 + 0.5) as u16;
    }
}
