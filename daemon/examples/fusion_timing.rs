//! Times fusion of one simulated 8-camera frame set: back-projection + crop, then the budget
//! downsampling. `cargo run --release -p dexrig-fitd --example fusion_timing`.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::time::Instant;

use dexrig_capture::sim::SimSource;
use dexrig_capture::Source;
use dexrig_fit::math::{Pose, Vec3};
use dexrig_track::fusion::{Fusion, FusionOptions};

fn main() {
    let cams = dexrig_capture::sim::sim_cameras();
    let mut frames = Vec::new();
    for i in 0..8 {
        let mut s = SimSource::new(i, 30.0, true, 1).unwrap();
        let mut buf = vec![0u16; 640 * 480];
        s.next_frame(150, &mut buf).unwrap();
        frames.push(buf);
    }
    for stride in [1usize, 2, 3] {
        for budget in [0usize, 6000] {
            let f = Fusion::new(
                &cams,
                Pose::identity(),
                FusionOptions {
                    min: Vec3::new(-0.35, -0.35, 0.008),
                    max: Vec3::new(0.35, 0.35, 0.5),
                    min_depth_m: 0.2,
                    max_depth_m: 2.0,
                    pixel_stride: stride,
                    budget,
                    voxel_m: 0.002,
                    edge_step_m: 0.01,
                },
            );
            let input: Vec<Option<(&[u16], f32)>> =
                frames.iter().map(|d| Some((&d[..], 0.001f32))).collect();
            let mut out = Vec::new();
            let mut ts = Vec::new();
            let mut st = Default::default();
            for _ in 0..20 {
                let t = Instant::now();
                st = f.fuse(&input, &mut out);
                ts.push(t.elapsed().as_secs_f64() * 1e3);
            }
            ts.sort_by(f64::total_cmp);
            println!(
                "stride {stride} budget {budget}: {:.2} ms p50, {st:?}",
                ts[10]
            );
        }
    }
}
