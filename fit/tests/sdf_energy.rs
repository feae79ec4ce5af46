//! Closest-point queries against brute force, Eq. 7 gradients against finite differences, and
//! world-frame queries against local ones.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use dexrig_fit::energy::{
    chain_vertex_gradient, e_depth, e_depth_and_gradient, e_depth_vertex_gradient, EnergyOptions,
    Loss,
};
use dexrig_fit::math::{retract, Pose, Twist, Vec3};
use dexrig_fit::mesh::shapes::{builtin, ellipsoid_mesh};
use dexrig_fit::mesh::Mesh;
use dexrig_fit::rng::Rng;
use dexrig_fit::sdf::MeshSdf;
use proptest::prelude::*;

mod fuzz_support;

/// A random closed blob: an icosphere with random smooth radial bumps.
fn random_blob(seed: u64) -> Mesh {
    let mut rng = Rng::new(seed);
    let base = ellipsoid_mesh(
        Vec3::new(
            rng.range(0.03, 0.08),
            rng.range(0.03, 0.08),
            rng.range(0.03, 0.08),
        ),
        2,
    );
    let dirs: Vec<(Vec3, f64)> = (0..4)
        .map(|_| (rng.unit_vector(), rng.range(-0.15, 0.15)))
        .collect();
    let v = base
        .vertices()
        .iter()
        .map(|p| {
            let u = p.normalize();
            let s: f64 = dirs.iter().map(|(d, a)| a * (3.0 * u.dot(d)).sin()).sum();
            p * (1.0 + s)
        })
        .collect();
    Mesh::new(v, base.faces().to_vec(), "blob").unwrap()
}

/// Random triangle soup (not closed): tests the BVH on arbitrary geometry.
fn random_soup(seed: u64, n: usize) -> Mesh {
    let mut rng = Rng::new(seed);
    let mut v = Vec::new();
    let mut f = Vec::new();
    for i in 0..n {
        let c = Vec3::new(
            rng.range(-0.1, 0.1),
            rng.range(-0.1, 0.1),
            rng.range(-0.1, 0.1),
        );
        for _ in 0..3 {
            v.push(
                c + Vec3::new(
                    rng.range(-0.02, 0.02),
                    rng.range(-0.02, 0.02),
                    rng.range(-0.02, 0.02),
                ),
            );
        }
        f.push([3 * i as u32, 3 * i as u32 + 1, 3 * i as u32 + 2]);
    }
    Mesh::new(v, f, "soup").unwrap()
}

proptest! {
    // A fixed seed and case count (CI); `PROPTEST_SEED` / `PROPTEST_CASES` explore others.
    #![proptest_config(fuzz_support::seeded(24, 0x5df0_e4e7))]

    #[test]
    fn closest_point_matches_brute_force(seed in 0u64..1_000_000, soup in any::<bool>()) {
        let mesh = if soup { random_soup(seed, 300) } else { random_blob(seed) };
        let sdf = MeshSdf::new(&mesh, "random").unwrap();
        let mut rng = Rng::new(seed ^ 0xABCD);
        for _ in 0..200 {
            let p = Vec3::new(rng.range(-0.15, 0.15), rng.range(-0.15, 0.15), rng.range(-0.15, 0.15));
            let bvh = sdf.closest(&p).unwrap();
            let brute = sdf.closest_brute_force(&p).unwrap();
            prop_assert!((bvh.distance - brute.distance).abs() < 1e-6,
                "bvh {} brute {}", bvh.distance, brute.distance);
            // The reported point really is on the reported triangle at those barycentrics.
            let tri = mesh.triangle(bvh.triangle as usize).unwrap();
            let q = tri[0] * bvh.bary[0] + tri[1] * bvh.bary[1] + tri[2] * bvh.bary[2];
            prop_assert!((q - bvh.point).norm() < 1e-12);
            prop_assert!((bvh.bary.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            prop_assert!(bvh.bary.iter().all(|b| *b >= -1e-12 && *b <= 1.0 + 1e-12));
            // A warm-start hint (any triangle) never changes the answer.
            let hint = (rng.next_u64() % mesh.faces().len() as u64) as u32;
            let hinted = sdf.closest_with_hint(&p, f64::MAX, Some(hint)).unwrap();
            prop_assert!((hinted.distance - brute.distance).abs() < 1e-6);
            // Gated query agrees inside the gate and refuses outside it.
            match sdf.closest_within(&p, 0.01) {
                Some(g) => prop_assert!((g.distance - brute.distance).abs() < 1e-6 && g.distance <= 0.01),
                None => prop_assert!(brute.distance > 0.01 - 1e-6),
            }
        }
    }
}

#[test]
fn sign_agrees_with_analytic_sphere() {
    let m = ellipsoid_mesh(Vec3::new(0.05, 0.05, 0.05), 4);
    let sdf = MeshSdf::new(&m, "sphere").unwrap();
    assert!(sdf.is_oriented());
    let mut rng = Rng::new(5);
    for _ in 0..500 {
        let p = rng.unit_vector() * rng.range(0.0, 0.1);
        let r = p.norm();
        if (r - 0.05).abs() < 0.001 {
            continue; // faceting band
        }
        let s = sdf.signed_distance(&p).unwrap();
        assert_eq!(s < 0.0, r < 0.05, "r {r} s {s}");
        assert!((s - (r - 0.05)).abs() < 0.0006, "r {r} s {s}");
    }
}

#[test]
fn sign_is_right_at_box_edges_and_corners() {
    let ext = Vec3::new(0.16, 0.21, 0.07);
    let sdf = MeshSdf::new(&builtin("box").unwrap(), "box").unwrap();
    let mut rng = Rng::new(21);
    let h = ext / 2.0;
    let mut near_features = 0;
    for _ in 0..3000 {
        // Points near a random corner or edge, within ±3 mm of the surface.
        let sx = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let sy = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let sz = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let mut p = Vec3::new(sx * h.x, sy * h.y, sz * h.z)
            + Vec3::new(
                rng.range(-0.003, 0.003),
                rng.range(-0.003, 0.003),
                rng.range(-0.003, 0.003),
            );
        if rng.uniform() < 0.5 {
            p.x = rng.range(-h.x, h.x); // along an edge instead
        }
        let inside = p.x.abs() < h.x && p.y.abs() < h.y && p.z.abs() < h.z;
        let c = sdf.closest(&p).unwrap();
        if c.bary.iter().filter(|b| **b < 1e-9).count() > 0 {
            near_features += 1;
        }
        assert_eq!(c.inside, inside, "{p:?} d {}", c.distance);
    }
    assert!(
        near_features > 500,
        "test did not exercise edges/corners ({near_features})"
    );
}

#[test]
fn world_query_equals_local_query_through_inverse_pose() {
    let mesh = builtin("box").unwrap();
    let sdf = MeshSdf::new(&mesh, "box").unwrap();
    let pose = Pose::new(Vec3::new(0.3, -0.2, 0.7), Vec3::new(0.4, -0.9, 0.2));
    let mut rng = Rng::new(9);
    for _ in 0..500 {
        let pw = pose.translation.vector + rng.unit_vector() * rng.range(0.0, 0.2);
        let world = sdf.closest_world(&pose, &pw).unwrap();
        let local_p = pose.inverse_transform_point(&pw.into()).coords;
        let local = sdf.closest(&local_p).unwrap();
        assert!((world.distance - local.distance).abs() < 1e-12);
        let back = pose.transform_point(&local.point.into()).coords;
        assert!((world.point - back).norm() < 1e-12);
        assert_eq!(world.triangle, local.triangle);
    }
}

/// Points near the surface but away from edges, so the closest triangle is unique and stays the
/// same under the finite-difference perturbation.
fn points_off_ties(sdf: &MeshSdf, pose: &Pose, n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::new();
    while out.len() < n {
        let t = (rng.next_u64() % sdf.triangle_count() as u64) as usize;
        let f = sdf.faces()[t];
        let v = sdf.vertices();
        let (a, b, c) = (v[f[0] as usize], v[f[1] as usize], v[f[2] as usize]);
        let (u, w) = (rng.range(0.15, 0.7), rng.range(0.15, 0.7));
        if u + w > 0.85 {
            continue;
        }
        let q = a * (1.0 - u - w) + b * u + c * w;
        let p = q + sdf.face_normal(t as u32) * rng.range(-0.004, 0.004);
        // Keep only points whose closest triangle is t by a clear margin.
        let cp = sdf.closest(&p).unwrap();
        if cp.triangle as usize != t {
            continue;
        }
        out.push(pose.transform_point(&p.into()).coords);
    }
    out
}

fn fd_gradient(sdf: &MeshSdf, pose: &Pose, pts: &[Vec3], opts: &EnergyOptions) -> Twist {
    let h = 1e-6;
    let mut g = Twist::zeros();
    for k in 0..6 {
        let mut e = Twist::zeros();
        e[k] = h;
        let plus = e_depth_and_gradient(sdf, &retract(pose, &e), pts, opts).energy;
        let minus = e_depth_and_gradient(sdf, &retract(pose, &(-e)), pts, opts).energy;
        g[k] = (plus - minus) / (2.0 * h);
    }
    g
}

#[test]
fn analytic_gradient_matches_central_differences() {
    for (name, seed) in [("box", 1u64), ("cylinder", 2), ("sphere", 3)] {
        let mesh = builtin(name).unwrap();
        let sdf = MeshSdf::new(&mesh, name).unwrap();
        let pose = Pose::new(Vec3::new(0.1, 0.05, 0.6), Vec3::new(0.3, 0.2, -0.5));
        let pts = points_off_ties(&sdf, &pose, 400, seed);
        for opts in [
            EnergyOptions::EXACT,
            EnergyOptions {
                gate: None,
                loss: Loss::Huber { delta: 0.002 },
            },
        ] {
            let analytic = e_depth_and_gradient(&sdf, &pose, &pts, &opts).gradient;
            let numeric = fd_gradient(&sdf, &pose, &pts, &opts);
            let rel = (analytic - numeric).norm() / numeric.norm();
            assert!(
                rel <= 1e-4,
                "{name} {opts:?}: rel {rel:e}\n a {analytic:?}\n n {numeric:?}"
            );
        }
    }
}

#[test]
fn vertex_gradient_eq7_chains_to_the_pose_gradient() {
    let mesh = builtin("cylinder").unwrap();
    let sdf = MeshSdf::new(&mesh, "cylinder").unwrap();
    let pose = Pose::new(Vec3::new(-0.1, 0.2, 0.5), Vec3::new(-0.3, 0.6, 0.1));
    let pts = points_off_ties(&sdf, &pose, 300, 4);
    let (e, vgrad) = e_depth_vertex_gradient(&sdf, &pose, &pts);
    assert!((e - e_depth(&sdf, &pose, &pts)).abs() < 1e-15);
    let chained = chain_vertex_gradient(&pose, sdf.vertices(), &vgrad);
    let direct = e_depth_and_gradient(&sdf, &pose, &pts, &EnergyOptions::EXACT).gradient;
    assert!(
        (chained - direct).norm() <= 1e-9 * direct.norm(),
        "{chained:?} vs {direct:?}"
    );

    // And Eq. 7 itself against finite differences on one vertex coordinate at a time.
    let mut rng = Rng::new(11);
    let h = 1e-7;
    let mut checked = 0;
    while checked < 20 {
        let n = (rng.next_u64() % mesh.vertices().len() as u64) as usize;
        if vgrad[n].norm() < 1e-6 {
            continue;
        }
        for m in 0..3 {
            let moved = |s: f64| {
                let mut v = mesh.vertices().to_vec();
                // Vertex n moves by s along world axis m: object-frame offset Rᵀ e_m.
                let mut e = Vec3::zeros();
                e[m] = s;
                v[n] += pose.rotation.inverse_transform_vector(&e);
                let mm = Mesh::new(v, mesh.faces().to_vec(), "moved").unwrap();
                e_depth(&MeshSdf::new(&mm, "moved").unwrap(), &pose, &pts)
            };
            let numeric = (moved(h) - moved(-h)) / (2.0 * h);
            let rel = (numeric - vgrad[n][m]).abs() / vgrad[n].norm();
            assert!(
                rel < 1e-4,
                "vertex {n} axis {m}: analytic {} numeric {numeric}",
                vgrad[n][m]
            );
        }
        checked += 1;
    }
}
