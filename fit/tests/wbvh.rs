//! The 4-wide BVH under `MeshSdf` against parry3d's `TriMesh` (the reference it replaced) and
//! against brute force: same distance, a triangle that really is that close, on closed meshes,
//! soups with degenerate and sliver triangles, a real YCB scan, and after refits of a deforming
//! mesh.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use dexrig_fit::math::Vec3;
use dexrig_fit::mesh::shapes::{builtin, ellipsoid_mesh};
use dexrig_fit::mesh::Mesh;
use dexrig_fit::rng::Rng;
use dexrig_fit::sdf::MeshSdf;
use dexrig_fit::wbvh::WideBvh;
use parry3d::math::Vector as PVec;
use parry3d::query::PointQuery;
use parry3d::shape::TriMesh;
use proptest::prelude::*;

mod fuzz_support;

mod support;

fn parry_of(v: &[Vec3], f: &[[u32; 3]]) -> TriMesh {
    let pv = v
        .iter()
        .map(|x| PVec::new(x.x as f32, x.y as f32, x.z as f32))
        .collect();
    TriMesh::new(pv, f.to_vec()).unwrap()
}

fn parry_distance(t: &TriMesh, p: &Vec3) -> f64 {
    let q = PVec::new(p.x as f32, p.y as f32, p.z as f32);
    let proj = t.project_local_point(q, false);
    (proj.point - q).length() as f64
}

/// Distance from `p` to triangle `t` of (`v`, `f`), in f64.
fn tri_distance(v: &[Vec3], f: &[[u32; 3]], t: u32, p: &Vec3) -> f64 {
    let x = f[t as usize];
    let (a, b, c) = (v[x[0] as usize], v[x[1] as usize], v[x[2] as usize]);
    let seg = |a: Vec3, b: Vec3| {
        let e = b - a;
        let l = e.norm_squared();
        let s = if l > 0.0 {
            ((p - a).dot(&e) / l).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p - (a + s * e)).norm()
    };
    let edges = seg(a, b).min(seg(b, c)).min(seg(c, a));
    let (q, _) = dexrig_fit::geometry::closest_point_on_triangle(p, &a, &b, &c);
    let d = (p - q).norm();
    // Zero-area triangles: the point-triangle routine may not be defined there; the nearest
    // edge is the answer.
    if d.is_finite() {
        d.min(edges)
    } else {
        edges
    }
}

/// A soup with every awkward kind of triangle: slivers, needles, zero-area (collinear and
/// repeated corners), huge next to tiny, and many near-coplanar overlaps.
fn hostile_soup(seed: u64, n: usize) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut rng = Rng::new(seed);
    let mut v = Vec::new();
    let mut f = Vec::new();
    let r = |rng: &mut Rng, s: f64| Vec3::new(rng.range(-s, s), rng.range(-s, s), rng.range(-s, s));
    for i in 0..n as u32 {
        let c = r(&mut rng, 0.1);
        let (a, b, d) = match rng.next_u64() % 6 {
            0 => (c, c + r(&mut rng, 0.05), c + r(&mut rng, 1e-7)), // sliver
            1 => {
                let e = r(&mut rng, 0.05);
                (c, c + e, c + 0.5 * e) // collinear: zero area
            }
            2 => (c, c, c + r(&mut rng, 0.02)), // repeated corner
            3 => (c, c + r(&mut rng, 0.3), c + r(&mut rng, 0.3)), // large
            4 => (c, c + r(&mut rng, 1e-4), c + r(&mut rng, 1e-4)), // tiny
            _ => (c, c + r(&mut rng, 0.02), c + r(&mut rng, 0.02)),
        };
        v.extend([a, b, d]);
        f.push([3 * i, 3 * i + 1, 3 * i + 2]);
    }
    (v, f)
}

fn check(bvh: &WideBvh, v: &[Vec3], f: &[[u32; 3]], p: &Vec3) -> Result<(), TestCaseError> {
    let brute = (0..f.len() as u32)
        .map(|t| tri_distance(v, f, t, p))
        .fold(f64::INFINITY, f64::min);
    let (t, d2) = bvh
        .nearest([p.x as f32, p.y as f32, p.z as f32], f32::MAX)
        .unwrap();
    // The triangle it names is the nearest, to f32 resolution at this scale.
    let tol = 2e-6 * (1.0 + p.norm());
    prop_assert!(
        (tri_distance(v, f, t, p) - brute).abs() < tol,
        "triangle {t} at {} vs brute {brute}",
        tri_distance(v, f, t, p)
    );
    prop_assert!(((d2 as f64).sqrt() - brute).abs() < tol);
    Ok(())
}

proptest! {
    // A fixed seed and case count (CI); `PROPTEST_SEED` / `PROPTEST_CASES` explore others.
    #![proptest_config(fuzz_support::seeded(24, 0xb1d0_b1d0))]

    #[test]
    fn wide_tree_agrees_with_parry_and_brute_force(seed in 0u64..1_000_000, kind in 0u8..3) {
        let mesh = match kind {
            0 => ellipsoid_mesh(Vec3::new(0.05, 0.03, 0.08), 3),
            1 => builtin("box").unwrap(),
            _ => {
                let (v, f) = hostile_soup(seed, 400);
                Mesh::new_repaired(v, f, "soup").map(|(m, _)| m).unwrap_or_else(|_| builtin("cylinder").unwrap())
            }
        };
        let (v, f) = (mesh.vertices().to_vec(), mesh.faces().to_vec());
        let bvh = WideBvh::build(&v, &f);
        let parry = parry_of(&v, &f);
        let sdf = MeshSdf::new(&mesh, "m").unwrap();
        let mut rng = Rng::new(seed ^ 0x5EED);
        for _ in 0..150 {
            // Near the surface (the fitting case) and far away (the unbounded case).
            let s = if rng.uniform() < 0.7 { 0.12 } else { 2.0 };
            let p = Vec3::new(rng.range(-s, s), rng.range(-s, s), rng.range(-s, s));
            check(&bvh, &v, &f, &p)?;
            let c = sdf.closest(&p).unwrap();
            let pd = parry_distance(&parry, &p);
            prop_assert!((c.distance - pd).abs() < 2e-6 * (1.0 + p.norm()), "dexrig {} parry {pd}", c.distance);
        }
    }

    #[test]
    fn raw_soups_with_degenerate_triangles(seed in 0u64..1_000_000) {
        // Straight into the tree, no repair: zero-area and needle triangles stay in.
        let (v, f) = hostile_soup(seed, 300);
        let bvh = WideBvh::build(&v, &f);
        let mut rng = Rng::new(seed ^ 0xD1CE);
        for _ in 0..150 {
            let p = Vec3::new(rng.range(-0.2, 0.2), rng.range(-0.2, 0.2), rng.range(-0.2, 0.2));
            check(&bvh, &v, &f, &p)?;
        }
    }

    #[test]
    fn refit_after_deformation_stays_exact(seed in 0u64..1_000_000) {
        let base = ellipsoid_mesh(Vec3::new(0.05, 0.04, 0.07), 3);
        let mut sdf = MeshSdf::new_deformable(&base, "deforming").unwrap();
        let mut rng = Rng::new(seed);
        let mut v = base.vertices().to_vec();
        for _round in 0..3 {
            // A smooth bend plus per-vertex jitter: far from the build pose.
            let k = rng.range(-8.0, 8.0);
            for x in &mut v {
                let bend = k * x.z * x.z;
                *x += Vec3::new(bend, 0.0, 0.0)
                    + 0.004 * Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
            }
            sdf.set_vertices(&v).unwrap();
            let parry = parry_of(&v, base.faces());
            for _ in 0..100 {
                let p = Vec3::new(rng.range(-0.15, 0.15), rng.range(-0.15, 0.15), rng.range(-0.15, 0.15));
                let c = sdf.closest(&p).unwrap();
                let brute = sdf.closest_brute_force(&p).unwrap();
                prop_assert!((c.distance - brute.distance).abs() < 1e-6);
                prop_assert!((c.distance - parry_distance(&parry, &p)).abs() < 2e-6);
            }
        }
    }
}

/// The real scan the benchmark uses, when the data is present (CI requires it).
#[test]
fn ycb_drill_against_brute_force() {
    let Some(path) = support::data_file("ycb/035_power_drill.obj") else {
        return;
    };
    let (mesh, _) =
        dexrig_fit::mesh::load_mesh_repaired(&path, dexrig_fit::mesh::MeshUnits::Metres).unwrap();
    let sdf = MeshSdf::new(&mesh, "drill").unwrap();
    let parry = parry_of(mesh.vertices(), mesh.faces());
    let mut rng = Rng::new(35);
    for _ in 0..300 {
        let t = (rng.next_u64() % mesh.faces().len() as u64) as usize;
        let tri = mesh.triangle(t).unwrap();
        let p = (tri[0] + tri[1] + tri[2]) / 3.0
            + 0.01
                * Vec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                );
        let c = sdf.closest(&p).unwrap();
        let b = sdf.closest_brute_force(&p).unwrap();
        assert!(
            (c.distance - b.distance).abs() < 1e-6,
            "{} vs {}",
            c.distance,
            b.distance
        );
        assert!((c.distance - parry_distance(&parry, &p)).abs() < 2e-6);
    }
}
