//! Criterion benches over the fitting core's hot paths: closest-point queries, E_depth with
//! gradient, one LM linearisation, and a full warm-started rigid solve.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use dexrig_fit::energy::{e_depth_and_gradient, EnergyOptions};
use dexrig_fit::grid::SdfGrid;
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::rng::Rng;
use dexrig_fit::sdf::MeshSdf;
use dexrig_fit::solver::{linearize, solve_lm, LmOptions};
use std::hint::black_box;

fn near_surface_points(sdf: &MeshSdf, n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = Rng::new(seed);
    let v = sdf.vertices();
    (0..n)
        .map(|_| {
            let i = (rng.next_u64() % v.len() as u64) as usize;
            v[i] + rng.unit_vector() * rng.range(0.0, 0.005)
        })
        .collect()
}

fn benches(c: &mut Criterion) {
    let Some(mesh) = builtin("box") else { return };
    let Ok(sdf) = MeshSdf::new(&mesh, "box") else {
        return;
    };
    let pts = near_surface_points(&sdf, 20_000, 7);
    c.bench_function("closest_point_20k_box", |b| {
        b.iter(|| {
            let mut s = 0.0;
            for p in &pts {
                s += sdf.closest(p).map_or(0.0, |c| c.distance);
            }
            black_box(s)
        })
    });
    c.bench_function("closest_point_gated_1cm_20k_box", |b| {
        b.iter(|| {
            let mut s = 0.0;
            for p in &pts {
                s += sdf.closest_within(p, 0.01).map_or(0.0, |c| c.distance);
            }
            black_box(s)
        })
    });
    let pose = Pose::identity();
    c.bench_function("e_depth_gradient_20k_box", |b| {
        b.iter(|| {
            black_box(e_depth_and_gradient(
                &sdf,
                &pose,
                &pts,
                &EnergyOptions::EXACT,
            ))
        })
    });
    c.bench_function("lm_linearize_robust_20k_box_cold", |b| {
        b.iter(|| {
            black_box(linearize(
                &sdf,
                &pose,
                &pts,
                &EnergyOptions::ROBUST,
                &mut Vec::new(),
            ))
        })
    });
    let mut hints = Vec::new();
    c.bench_function("lm_linearize_robust_20k_box_warm_hints", |b| {
        b.iter(|| {
            black_box(linearize(
                &sdf,
                &pose,
                &pts,
                &EnergyOptions::ROBUST,
                &mut hints,
            ))
        })
    });
    if let Ok(grid) = SdfGrid::new(&sdf, "box", 0.002, 0.02) {
        c.bench_function("lm_linearize_robust_20k_box_grid", |b| {
            b.iter(|| {
                black_box(linearize(
                    &grid,
                    &pose,
                    &pts,
                    &EnergyOptions::ROBUST,
                    &mut Vec::new(),
                ))
            })
        });
    }
    let init = Pose::new(
        Vec3::new(0.003, -0.002, 0.002),
        Vec3::new(0.02, -0.01, 0.03),
    );
    c.bench_function("lm_solve_warm_20k_box", |b| {
        b.iter(|| black_box(solve_lm(&sdf, &init, &pts, &LmOptions::default())))
    });
}

criterion_group!(hot, benches);
criterion_main!(hot);
