//! With noise off, simulated depth of a known plane and a known box matches the analytic depth.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::math::{look_at, Pose, Vec3};
use dexrig_fit::mesh::shapes::box_mesh;
use dexrig_fit::render::{render_depth, DepthImage, RenderItem};
use dexrig_fit::synth::{table_mesh, table_pose};

#[test]
fn plane_and_box_match_analytic_depth() {
    // A camera 0.8 m above the table looking straight down; a 0.1 m cube on the table.
    let k = Intrinsics::d415_640x480();
    let cam = Camera {
        serial: "t".into(),
        intrinsics: k,
        pose: look_at(&Vec3::new(0.0, 0.0, 0.8), &Vec3::zeros(), &Vec3::y()),
    };
    let table = table_mesh();
    let cube = box_mesh(Vec3::new(0.1, 0.1, 0.1), 0.02);
    let items = [
        RenderItem {
            vertices: table.vertices(),
            faces: table.faces(),
            pose: table_pose(),
        },
        RenderItem {
            vertices: cube.vertices(),
            faces: cube.faces(),
            pose: Pose::translation(0.0, 0.0, 0.05),
        },
    ];
    let mut img = DepthImage::empty(k.width, k.height);
    render_depth(&cam, &items, &mut img);
    let (mut on_box, mut on_table) = (0, 0);
    for v in 0..k.height {
        for u in 0..k.width {
            let z = f64::from(img.data[(v * k.width + u) as usize]);
            // Where does this pixel's ray hit? x, y at the cube's top (z = 0.7 from the camera).
            let ray = k.back_project(f64::from(u), f64::from(v), 1.0);
            let at_top = ray * 0.7;
            let inside_top = at_top.x.abs() < 0.0499 && at_top.y.abs() < 0.0499;
            let at_table = ray * 0.8;
            let outside_box = at_table.x.abs() > 0.0501 || at_table.y.abs() > 0.0501;
            if inside_top {
                assert!((z - 0.7).abs() < 1e-5, "pixel ({u},{v}) box top: {z}");
                on_box += 1;
            } else if outside_box && (at_top.x.abs() > 0.0501 || at_top.y.abs() > 0.0501) {
                assert!((z - 0.8).abs() < 1e-5, "pixel ({u},{v}) table: {z}");
                on_table += 1;
            }
        }
    }
    assert!(on_box > 5000 && on_table > 100_000, "{on_box} {on_table}");
}
