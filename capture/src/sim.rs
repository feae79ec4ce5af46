//! The simulated D415: renders one camera of the built-in 8-camera ring rig looking at the
//! scripted grasp (default hand with forearm, a can on the table), with D415-like noise
//! (σ(z), stereo shadows, holes at depth edges and flying pixels at silhouettes:
//! [`D415Noise::with_edge_artifacts`]), quantised to millimetres. Deterministic for a given seed.
//! The scene itself is `dexrig_sim::scene` (re-exported here).

use dexrig_fit::camera::Camera;
use dexrig_fit::math::Pose;
use dexrig_fit::render::DepthImage;
use dexrig_sim::noise::{D415Noise, Rng};

use crate::source::{FrameMeta, Source, SourceError, SourceInfo};

pub use dexrig_sim::placement::{ObjectsPose, Placement};
pub use dexrig_sim::scene::{
    data_dir, quantise_mm, sim_cameras, sim_serial, SceneError, SceneObject, SceneSpec, SimHand,
    SimObjects, SimScene, HAND_AWAY_FRAMES, SIM_YCB_OBJECTS,
};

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
        Self::with_scene(index, fps, noise, seed, &SceneSpec::default())
    }

    /// Like [`SimSource::new`], rendering the scene of `spec`.
    ///
    /// # Errors
    /// An index outside the rig, or a scene that cannot be built ([`SimScene::with_spec`]).
    pub fn with_scene(
        index: usize,
        fps: f64,
        noise: bool,
        seed: u64,
        spec: &SceneSpec,
    ) -> Result<Self, SourceError> {
        Self::with_placement(index, fps, noise, seed, spec, Placement::default())
    }

    /// Like [`SimSource::with_scene`], the table objects placed by `placement`
    /// ([`SimScene::with_placement`]; upright is [`SimSource::with_scene`]).
    ///
    /// # Errors
    /// An index outside the rig, or a scene that cannot be built.
    pub fn with_placement(
        index: usize,
        fps: f64,
        noise: bool,
        seed: u64,
        spec: &SceneSpec,
        placement: Placement,
    ) -> Result<Self, SourceError> {
        let camera = sim_cameras()
            .into_iter()
            .nth(index)
            .ok_or_else(|| SourceError::Device {
                serial: sim_serial(index),
                message: "the sim rig has cameras 0–7".into(),
            })?;
        let scene = SimScene::with_placement(spec, placement).map_err(|e| SourceError::Device {
            serial: camera.serial.clone(),
            message: e.to_string(),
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
        let loop_s = self.scene.frames() as f64 / 30.0;
        if !(seconds.is_finite() && (0.0..loop_s).contains(&seconds)) {
            return Err(SourceError::Device {
                serial: self.camera.serial.clone(),
                message: format!("--hold-at {seconds:?}: use 0 to {loop_s} s (the grasp loop)"),
            });
        }
        self.hold = Some((seconds * 30.0).round() as u64);
        Ok(self)
    }

    /// The scene slot that `slot` shows (the held one, if any).
    fn scene_slot(&self, slot: u64) -> u64 {
        self.hold.unwrap_or(slot)
    }

    /// The scene this camera renders.
    pub fn scene(&self) -> &SimScene {
        &self.scene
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
        let (hand, _) = SimSource::truth(self, slot);
        let kp = self.scene.keypoints(self.scene_slot(slot));
        let mut poses = [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]; dexrig_ipc_schema::MAX_TRUTH_OBJECTS];
        let objects = self.scene.object_poses(self.scene_slot(slot));
        for (out, object) in poses.iter_mut().zip(&objects) {
            let q = object.rotation.coords; // x, y, z, w
            let t = object.translation.vector;
            *out = [q.x, q.y, q.z, q.w, t.x, t.y, t.z];
        }
        Some(dexrig_ipc_schema::TruthMessage {
            magic: dexrig_ipc_schema::SCHEMA_MAGIC,
            version: dexrig_ipc_schema::SCHEMA_VERSION,
            object_count: objects.len().min(dexrig_ipc_schema::MAX_TRUTH_OBJECTS) as u16,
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
            host_capture_ns: None,
        })
    }
}
