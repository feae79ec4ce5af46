//! The daemon's search cloud of the sim scene, in-process: the scene `dexrig bench accuracy`
//! renders (the scripted grasp, the YCB scans or the built-in shapes, the 8 sim cameras with
//! the capture sim's D415 noise and edge artefacts), fused as the daemon fuses it (its default
//! workspace crop, pixel stride and flying-pixel filter, then its 3,000-point search cloud),
//! with the points the objects explain at their true poses. For studying the hand search
//! (`acquire::acquire_hand`, `check_hand`) on exactly what the daemon sees, without processes.

use dexrig_capture::sim::{SceneSpec, SimScene};
use dexrig_fit::acquire::{explained_by, AcquireOptions};
use dexrig_fit::hand::{HandModel, HandPose, HandShape};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::render::DepthImage;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::noise::{D415Noise, Rng};

/// Why the scene's cloud could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SceneCloudError {
    /// The sim scene did not build.
    #[error(transparent)]
    Scene(#[from] dexrig_capture::sim::SceneError),
    /// The daemon's configuration of it did not parse.
    #[error(transparent)]
    Config(#[from] dexrig_track::config::ConfigError),
    /// An object's BVH did not build.
    #[error(transparent)]
    Bvh(#[from] dexrig_fit::sdf::SdfError),
}

/// Points of the daemon's search cloud.
pub const SEARCH_POINTS: usize = 3000;

/// One slot of the scene as the daemon's hand search gets it.
pub struct SearchCloud {
    /// Fused, downsampled points (world frame, m).
    pub points: Vec<Vec3>,
    /// Per point: within 12 mm of an object at its true pose.
    pub explained: Vec<bool>,
    /// The rendered hand's 21 keypoints (world frame, m).
    pub truth: [Vec3; 21],
}

/// The scene, the daemon's configuration for it, its fusion and the objects' distance fields.
pub struct SceneCloud {
    scene: SimScene,
    cfg: dexrig_track::config::Resolved,
    fusion: dexrig_track::fusion::Fusion,
    sdfs: Vec<MeshSdf>,
    noise: D415Noise,
    rng: Rng,
}

impl SceneCloud {
    /// The scene of `spec`; `seed` seeds the depth noise.
    ///
    /// # Errors
    /// A scene that does not build (a bad hand scale, a missing or invalid hand file) or a
    /// mesh that does not load.
    pub fn new(spec: &SceneSpec, seed: u64) -> Result<Self, SceneCloudError> {
        let scene = SimScene::with_spec(spec)?;
        let side = if spec.side == dexrig_fit::hand::Side::Left {
            "left"
        } else {
            "right"
        };
        let text = format!(
            "[cameras]\nsim = 8\nfps = 30\n\n{}[hand]\nside = \"{side}\"\n",
            crate::launch::object_config(spec)
        );
        let cfg = dexrig_track::config::parse(&text, "scene_cloud", std::path::Path::new("."))?;
        let fusion = dexrig_track::fusion::fusion_for(&cfg);
        let sdfs = cfg
            .objects
            .iter()
            .map(|o| MeshSdf::new(&o.mesh, &o.name))
            .collect::<Result<_, _>>()?;
        Ok(Self {
            scene,
            cfg,
            fusion,
            sdfs,
            noise: D415Noise::with_edge_artifacts(),
            rng: Rng::new(seed),
        })
    }

    /// Renders, adds noise to, quantises and fuses `slot` as the daemon would.
    pub fn observe(&mut self, slot: u64) -> SearchCloud {
        let mut parts: Vec<Vec<Vec3>> = Vec::new();
        for (i, cam) in self.cfg.cameras.iter().enumerate() {
            let k = cam.intrinsics;
            let mut img = DepthImage::empty(k.width, k.height);
            self.scene.render(i, slot, &mut img);
            self.noise.apply(&mut img, k.fx, &mut self.rng);
            let mut mm = vec![0u16; img.data.len()];
            dexrig_capture::sim::quantise_mm(&img, &mut mm);
            let mut pts = Vec::new();
            self.fusion.project(i, &mm, 0.001, &mut pts);
            parts.push(pts);
        }
        let refs: Vec<&[Vec3]> = parts.iter().map(Vec::as_slice).collect();
        let points = self.fusion.combine_fixed(&refs, SEARCH_POINTS);
        let objs: Vec<(&MeshSdf, Pose)> = self
            .sdfs
            .iter()
            .zip(self.scene.object_poses(slot))
            .collect();
        SearchCloud {
            explained: explained_by(&points, &objs, 0.012),
            points,
            truth: self.scene.keypoints(slot),
        }
    }

    /// The tracker's hand model (the daemon's default for this side) and its shape.
    pub fn tracker_hand(&self) -> (&HandModel, &HandShape) {
        (&self.cfg.hand.model, &self.cfg.hand.shape)
    }

    /// `T_world_table` of the daemon's configuration.
    pub fn table(&self) -> Pose {
        self.cfg.table
    }

    /// The daemon's search settings: its workspace and the model's own length.
    pub fn acquire_options(&self) -> AcquireOptions {
        let model = &self.cfg.hand.model;
        let kp = model
            .pose(&model.shaped(&[0.0; 10]), &HandPose::default())
            .keypoints(model);
        AcquireOptions {
            workspace_min: Vec3::from(self.cfg.workspace.min),
            workspace_max: Vec3::from(self.cfg.workspace.max),
            hand_length_m: (kp[12] - kp[0]).norm().clamp(0.12, 0.26),
            ..AcquireOptions::default()
        }
    }
}
