//! Builders of the Foxglove messages the daemon records (the topics and the JSON schemas of
//! its own live in `dexrig_contract::recording`). Frames: `world`, `cam/<serial>` (optical frame: x right, y down, z forward),
//! `object/<name>`, `hand` (the hand's root joint).

use foxglove::schemas::{
    packed_element_field::NumericType, CameraCalibration, Color, FrameTransform,
    PackedElementField, Point3, PointCloud, Pose as FgPose, Quaternion, RawImage, SceneEntity,
    Timestamp, TriangleListPrimitive, Vector3,
};

use dexrig_fit::camera::Camera;
use dexrig_fit::math::{Pose, Vec3};

/// A Foxglove timestamp from Unix-epoch nanoseconds.
pub fn ts(unix_ns: u64) -> Timestamp {
    Timestamp::new(
        (unix_ns / 1_000_000_000) as u32,
        (unix_ns % 1_000_000_000) as u32,
    )
}

/// A Foxglove pose.
pub fn pose(p: &Pose) -> FgPose {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    FgPose {
        position: Some(Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        }),
        orientation: Some(Quaternion {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        }),
    }
}

/// `parent → child` transform at `unix_ns`.
pub fn transform(parent: &str, child: &str, p: &Pose, unix_ns: u64) -> FrameTransform {
    let fp = pose(p);
    FrameTransform {
        timestamp: Some(ts(unix_ns)),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: fp.position,
        rotation: fp.orientation,
    }
}

/// A 16UC1 depth image (little-endian u16 in the camera's depth unit).
pub fn depth_image(serial: &str, width: u32, height: u32, depth: &[u16], unix_ns: u64) -> RawImage {
    crate::depth::encode(serial, width, height, depth, unix_ns)
}

/// The camera's pinhole calibration (no distortion: D415 depth is rectified).
pub fn calibration(c: &Camera, unix_ns: u64) -> CameraCalibration {
    let k = c.intrinsics;
    CameraCalibration {
        timestamp: Some(ts(unix_ns)),
        frame_id: format!("cam/{}", c.serial),
        width: k.width,
        height: k.height,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

/// A world-frame x, y, z float32 point cloud.
pub fn point_cloud(points: &[Vec3], unix_ns: u64) -> PointCloud {
    let mut data = Vec::with_capacity(points.len() * 12);
    for p in points {
        for c in [p.x, p.y, p.z] {
            data.extend_from_slice(&(c as f32).to_le_bytes());
        }
    }
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.into(),
        offset,
        r#type: NumericType::Float32 as i32,
    };
    PointCloud {
        timestamp: Some(ts(unix_ns)),
        frame_id: "world".into(),
        pose: Some(pose(&Pose::identity())),
        point_stride: 12,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        data: data.into(),
    }
}

/// A triangle mesh entity in `frame_id`, vertices in that frame (m).
pub fn mesh_entity(
    id: &str,
    frame_id: &str,
    vertices: &[Vec3],
    faces: &[[u32; 3]],
    color: [f64; 4],
    unix_ns: u64,
) -> SceneEntity {
    SceneEntity {
        timestamp: Some(ts(unix_ns)),
        frame_id: frame_id.into(),
        id: id.into(),
        frame_locked: true,
        triangles: vec![TriangleListPrimitive {
            pose: Some(pose(&Pose::identity())),
            points: vertices
                .iter()
                .map(|v| Point3 {
                    x: v.x,
                    y: v.y,
                    z: v.z,
                })
                .collect(),
            color: Some(Color {
                r: color[0],
                g: color[1],
                b: color[2],
                a: color[3],
            }),
            colors: Vec::new(),
            indices: faces.iter().flatten().copied().collect(),
        }],
        ..Default::default()
    }
}
