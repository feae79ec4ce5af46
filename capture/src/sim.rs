//! The simulated D415: renders one camera of the built-in 8-camera ring rig looking at the
//! scripted grasp (default hand with forearm, a can on the table), with D415-like noise
//! (σ(z), stereo shadows, holes at depth edges and flying pixels at silhouettes:
//! [`D415Noise::with_edge_artifacts`]), quantised to millimetres. Deterministic for a given seed.

use dexrig_fit::camera::{ring_rig, Camera, Intrinsics};
use dexrig_fit::grasp::{forearm_mesh, grasp_script, hand_with_forearm, GraspScript, GRASP_FRAMES};
use dexrig_fit::hand::{default_hand, HandModel, ShapedHand, Side};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::mesh::Mesh;
use dexrig_fit::noise::{D415Noise, Rng};
use dexrig_fit::render::{render_depth, DepthImage, RenderItem};
use dexrig_fit::sdf::MeshSdf;
use dexrig_fit::synth::{table_mesh, table_pose};

use crate::source::{FrameMeta, Source, SourceError, SourceInfo};

/// Serial of simulated camera `i`.
pub fn sim_serial(i: usize) -> String {
    format!("sim{i:02}")
}

/// The built-in sim rig's cameras (8 on a ring, 640×480).
pub fn sim_cameras() -> Vec<Camera> {
    ring_rig(
        8,
        0.55,
        &Vec3::new(0.0, 0.0, 0.1),
        Intrinsics::d415_640x480(),
    )
}

/// The scripted grasp scene every sim camera renders: the default right hand with a forearm
/// closing on a can (the built-in cylinder) on the table, looping every 10 s, seen by the 8
/// cameras of [`sim_cameras`]. Shared by [`SimSource`] and the benchmarks.
pub struct SimScene {
    cameras: Vec<Camera>,
    model: HandModel,
    shaped: ShapedHand,
    can: Mesh,
    arm: Mesh,
    table: Mesh,
    script: GraspScript,
}

impl SimScene {
    /// Builds the scene (the grasp script needs the can's BVH: tens of ms).
    ///
    /// # Errors
    /// A missing built-in mesh or a failed BVH build.
    pub fn new() -> Result<Self, String> {
        let model = default_hand(Side::Right);
        let shaped = model.shaped(&[0.0; 10]);
        let can = builtin("cylinder").ok_or_else(|| "no built-in cylinder".to_owned())?;
        let can_sdf = MeshSdf::new(&can, "can").map_err(|e| e.to_string())?;
        let script = grasp_script(&model, &shaped, &can_sdf, GRASP_FRAMES);
        Ok(Self {
            cameras: sim_cameras(),
            model,
            shaped,
            can,
            arm: forearm_mesh(),
            table: table_mesh(),
            script,
        })
    }

    /// Camera `i` of the rig (indices beyond 8 repeat the ring).
    pub fn camera(&self, i: usize) -> &Camera {
        &self.cameras[i % self.cameras.len()]
    }

    /// The true hand pose and object pose (`T_world_object`) at `slot`.
    pub fn truth(&self, slot: u64) -> (dexrig_fit::hand::HandPose, Pose) {
        let k = (slot % GRASP_FRAMES as u64) as usize;
        (self.script.hand[k], self.script.object[k])
    }

    /// The 21 true hand keypoints at `slot` (m, world).
    pub fn keypoints(&self, slot: u64) -> [Vec3; 21] {
        let (hand, _) = self.truth(slot);
        self.model.pose(&self.shaped, &hand).keypoints(&self.model)
    }

    /// Renders exact depth (m) of `slot` for camera `i` into `img` (pose, skin, raster).
    pub fn render(&self, i: usize, slot: u64, img: &mut DepthImage) {
        let (hand, object) = self.truth(slot);
        let posed = self.model.pose(&self.shaped, &hand);
        let [hand_item, arm_item] =
            hand_with_forearm(&self.model, &self.shaped, &hand, &posed, &self.arm);
        let items = [
            hand_item,
            arm_item,
            RenderItem {
                vertices: self.can.vertices(),
                faces: self.can.faces(),
                pose: object,
            },
            RenderItem {
                vertices: self.table.vertices(),
                faces: self.table.faces(),
                pose: table_pose(),
            },
        ];
        render_depth(self.camera(i), &items, img);
    }
}

/// Depth (m) to millimetres with rounding, saturating at 0 and 65535, as the sim publishes it.
pub fn quantise_mm(img: &DepthImage, out: &mut [u16]) {
    for (o, d) in out.iter_mut().zip(&img.data) {
        // d ≥ 0: +0.5 then truncation rounds; `as` saturates at 0 and 65535.
        *o = (f64::from(*d) * 1000.0 + 0.5) as u16;
    }
}

/// One simulated camera.
pub struct SimSource {
    index: usize,
    camera: Camera,
    scene: SimScene,
    noise: Option<D415Noise>,
    rng: Rng,
    image: DepthImage,
    fps: f64,
    hold: Option<u64>,
}

impl SimSource {
    /// Camera `index` (0–7) of the sim rig, frames at `fps` (Hz), noise (with edge artefacts)
    /// on or off, seeded.
    ///
    /// # Errors
    /// An index outside the rig.
    pub fn new(index: usize, fps: f64, noise: bool, seed: u64) -> Result<Self, SourceError> {
        let camera = sim_cameras()
            .into_iter()
            .nth(index)
            .ok_or_else(|| SourceError::Device {
                serial: sim_serial(index),
                message: "the sim rig has cameras 0–7".into(),
            })?;
        let scene = SimScene::new().map_err(|message| SourceError::Device {
            serial: camera.serial.clone(),
            message,
        })?;
        let k = camera.intrinsics;
        Ok(Self {
            index,
            camera,
            scene,
            noise: noise.then(D415Noise::with_edge_artifacts),
            rng: Rng::new(seed ^ (index as u64).wrapping_mul(0x9E37_79B9)),
            image: DepthImage::empty(k.width, k.height),
            fps,
            hold: None,
        })
    }

    /// Holds the scene at `seconds` of the scripted grasp: every frame shows that instant (a
    /// static scene; the noise still changes per frame). For tests whose premise is one
    /// moment of the script (the can alone on the table), whatever the machine's speed.
    ///
    /// # Errors
    /// A time that is not finite or not within the 10 s loop.
    pub fn hold_at(mut self, seconds: f64) -> Result<Self, SourceError> {
        let loop_s = dexrig_fit::grasp::GRASP_FRAMES as f64 / 30.0;
        if !(seconds.is_finite() && (0.0..loop_s).contains(&seconds)) {
            return Err(SourceError::Device {
                serial: self.camera.serial.clone(),
                message: format!("--hold-at {seconds}: use 0 to {loop_s} s (the grasp loop)"),
            });
        }
        self.hold = Some((seconds * 30.0).round() as u64);
        Ok(self)
    }

    /// The scene slot that `slot` shows (the held one, if any).
    fn scene_slot(&self, slot: u64) -> u64 {
        self.hold.unwrap_or(slot)
    }

    /// The true hand pose and object pose at `slot` (the script loops every 10 s).
    pub fn truth(&self, slot: u64) -> (dexrig_fit::hand::HandPose, Pose) {
        self.scene.truth(self.scene_slot(slot))
    }
}

impl Source for SimSource {
    fn info(&self) -> SourceInfo {
        SourceInfo {
            serial: self.camera.serial.clone(),
            width: self.camera.intrinsics.width,
            height: self.camera.intrinsics.height,
            depth_unit_m: 0.001,
            fps: self.fps,
            simulated: true,
            replayed: false,
        }
    }

    fn truth(&self, slot: u64) -> Option<dexrig_ipc_schema::TruthMessage> {
        let (hand, object) = SimSource::truth(self, slot);
        let kp = self.scene.keypoints(self.scene_slot(slot));
        let q = object.rotation.coords; // x, y, z, w
        let t = object.translation.vector;
        let mut poses = [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]; dexrig_ipc_schema::MAX_TRUTH_OBJECTS];
        poses[0] = [q.x, q.y, q.z, q.w, t.x, t.y, t.z];
        Some(dexrig_ipc_schema::TruthMessage {
            magic: dexrig_ipc_schema::SCHEMA_MAGIC,
            version: dexrig_ipc_schema::SCHEMA_VERSION,
            object_count: 1,
            frame_slot: slot,
            hand_params: hand.to_params(),
            keypoints: kp.map(|k| [k.x, k.y, k.z]),
            object_poses: poses,
        })
    }

    fn next_frame(&mut self, slot: u64, out: &mut [u16]) -> Result<FrameMeta, SourceError> {
        if out.len() != self.image.data.len() {
            return Err(SourceError::Buffer {
                serial: self.camera.serial.clone(),
                got: out.len(),
                want: self.image.data.len(),
            });
        }
        self.scene
            .render(self.index, self.scene_slot(slot), &mut self.image);
        if let Some(n) = &self.noise {
            n.apply(&mut self.image, self.camera.intrinsics.fx, &mut self.rng);
        }
        quantise_mm(&self.image, out);
        let period_ns = (1e9 / self.fps) as u64;
        Ok(FrameMeta {
            device_frame_counter: slot,
            device_timestamp_ns: slot * period_ns,
        })
    }
}
