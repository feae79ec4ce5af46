//! A scripted grasp for tests, the simulator and benchmarks: a right hand approaches a can
//! standing on the table, closes around it, lifts it and hands it over. Ground truth is exact.

use dexrig_fit::hand::{HandModel, HandPose, ShapedHand};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::cylinder_mesh;
use dexrig_fit::mesh::Mesh;
use dexrig_fit::sdf::MeshSdf;

/// Frames of the scripted grasp at 30 fps (10 s).
pub const GRASP_FRAMES: usize = 300;

/// Length of the sim's forearm (m): long enough to reach the workspace boundary, where a
/// real arm enters.
pub const FOREARM_LENGTH_M: f64 = 0.40;

/// The forearm: a 0.40 m cylinder of 27 mm radius, continuing the hand beyond the wrist.
pub fn forearm_mesh() -> Mesh {
    cylinder_mesh(0.027, FOREARM_LENGTH_M, 32, 8)
}

/// `T_hand_forearm`: the forearm along −x of the hand frame, starting 12 mm behind the wrist.
pub fn forearm_in_hand() -> Pose {
    Pose::from_parts(
        Vec3::new(-0.012 - FOREARM_LENGTH_M / 2.0, 0.0, 0.0).into(),
        nalgebra::UnitQuaternion::from_axis_angle(&Vec3::y_axis(), std::f64::consts::FRAC_PI_2),
    )
}

/// Render items for a posed hand (`posed`, world frame) and its forearm (`arm`, usually
/// [`forearm_mesh`]) attached at the wrist.
pub fn hand_with_forearm<'a>(
    model: &'a HandModel,
    shaped: &ShapedHand,
    pose: &HandPose,
    posed: &'a dexrig_fit::hand::Posed,
    arm: &'a Mesh,
) -> [dexrig_fit::render::RenderItem<'a>; 2] {
    [
        dexrig_fit::render::RenderItem {
            vertices: &posed.vertices,
            faces: &model.faces,
            pose: Pose::identity(),
        },
        dexrig_fit::render::RenderItem {
            vertices: arm.vertices(),
            faces: arm.faces(),
            pose: hand_root_pose(shaped, pose) * forearm_in_hand(),
        },
    ]
}

pub use dexrig_fit::hand::hand_root_pose;

/// The grasp script: poses per frame, and the flexion that closes the hand without
/// interpenetrating the can.
#[derive(Debug, Clone)]
pub struct GraspScript {
    /// Per-frame hand pose.
    pub hand: Vec<HandPose>,
    /// Per-frame object pose (`T_world_object`).
    pub object: Vec<Pose>,
}

fn flexed(base: &HandPose, s: f64, side: dexrig_fit::hand::Side) -> HandPose {
    HandPose {
        joints: dexrig_fit::hand::closed_joints(side, s),
        ..*base
    }
}

/// Builds the script for `model` grasping `can` (the built-in cylinder, standing on the table
/// at the origin), over `frames` frames.
pub fn grasp_script(
    model: &HandModel,
    shaped: &ShapedHand,
    can: &MeshSdf,
    frames: usize,
) -> GraspScript {
    grasp_script_at(
        model,
        shaped,
        can,
        Pose::translation(0.0, 0.0, 0.07),
        frames,
    )
}

/// Builds the script for `model` grasping `can`, a can of about 51 mm radius whose axis is its
/// object z, standing at `can_rest` (`T_world_object`; its axis through world x = y = 0), over
/// `frames` frames. A left hand (`model.side`) does the mirror image of the right hand's grasp
/// (world y mirrored): it comes from the same side, thumb up, and hands over towards −y.
pub fn grasp_script_at(
    model: &HandModel,
    shaped: &ShapedHand,
    can: &MeshSdf,
    can_rest: Pose,
    frames: usize,
) -> GraspScript {
    let n = frames.max(4);
    let m = if model.side == dexrig_fit::hand::Side::Left {
        -1.0
    } else {
        1.0
    };
    // Palm facing +x towards the can, fingers along −y (+y for a left hand), thumb up.
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
        Vec3::new(0.0, -m, 0.0),
        Vec3::new(0.0, 0.0, m),
        Vec3::new(-1.0, 0.0, 0.0),
    ]));
    let rq = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
    let j0 = shaped.joints[0];
    // Wrist so the palm mid-plane is 66 mm from the can axis and the palm centre at its middle.
    let mid = can_rest.translation.vector.z;
    let wrist = Vec3::new(-0.066, 0.04 * m, mid);
    let grasp = HandPose {
        global: rq.scaled_axis(),
        joints: [Vec3::zeros(); 15],
        trans: wrist - rq * j0,
    };
    // The largest closure (in 2% steps) that keeps every hand vertex outside the can.
    let inv = can_rest.inverse();
    let mut close = 0.0;
    for step in 1..=50 {
        let s = f64::from(step) * 0.02;
        let posed = model.pose(shaped, &flexed(&grasp, s, model.side));
        let inside = posed.vertices.iter().any(|v| {
            let p = inv.transform_point(&(*v).into()).coords;
            can.closest_within(&p, 0.02)
                .is_some_and(|c| c.inside || c.distance < 0.002)
        });
        if inside {
            break;
        }
        close = s;
    }
    let mut hand = Vec::with_capacity(n);
    let mut object = Vec::with_capacity(n);
    let approach = n * 3 / 10;
    let closing = n / 5;
    let lift = n * 3 / 10;
    for k in 0..n {
        let mut p = grasp;
        let mut obj = can_rest;
        let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
        if k < approach {
            let t = 1.0 - smooth(k as f64 / approach as f64);
            p.trans += Vec3::new(-0.12, 0.0, 0.08) * t;
            p = flexed(&p, 0.1 * close, model.side);
        } else if k < approach + closing {
            let t = smooth((k - approach) as f64 / closing as f64);
            p = flexed(&p, close * (0.1 + 0.9 * t), model.side);
        } else {
            p = flexed(&p, close, model.side);
            let t_lift = smooth(((k - approach - closing) as f64 / lift as f64).min(1.0));
            let t_over = smooth(
                ((k as f64 - (approach + closing + lift) as f64)
                    / (n - approach - closing - lift).max(1) as f64)
                    .clamp(0.0, 1.0),
            );
            // Lift 12 cm, then hand over: 10 cm along +y and 30° about the world z axis.
            let motion = Pose::translation(0.0, 0.10 * t_over * m, 0.12 * t_lift)
                * Pose::rotation(Vec3::z() * (30f64.to_radians() * t_over * m));
            // Apply the motion about the can's axis so hand and can move together.
            let pivot = can_rest.translation.vector;
            let m = Pose::translation(pivot.x, pivot.y, pivot.z)
                * motion
                * Pose::translation(-pivot.x, -pivot.y, -pivot.z);
            obj = m * can_rest;
            let root = m * hand_root_pose(shaped, &p);
            p.global = root.rotation.scaled_axis();
            // root is x ↦ R x + T; the pose convention is x ↦ R (x − j0) + j0 + t, so t = T + R j0 − j0.
            p.trans = root.translation.vector + root.rotation * j0 - j0;
        }
        hand.push(p);
        object.push(obj);
    }
    GraspScript { hand, object }
}
