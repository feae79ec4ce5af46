//! The automatic initialiser for objects resting upright on the table.
//!
//! What it does: takes the fused points between 1 cm and 40 cm above the table, drops those
//! near the tracked hand, groups the rest into clusters on a 1 cm voxel grid (26-connected),
//! and tries the objects still without a pose, in configuration order, on the largest clusters
//! not yet taken (up to [`CANDIDATES`]). For each cluster, it seeds the object upright (its
//! model frame's z along the table normal, its lowest vertex on the table top) under the
//! cluster's centroid at 12 yaw angles and solves each seed with the rigid LM on the cluster's
//! points; the object takes the cluster and pose of the lowest energy (so an arm resting on
//! the table is not mistaken for a can: it fits badly).
//!
//! What it cannot do: objects lying on their side or stacked, objects touching each other
//! (one cluster), or objects held in the hand; two similar objects may be swapped.
//! Rotationally symmetric objects get an arbitrary yaw.

use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::sdf::MeshSdf;
use dexrig_fit::solver::{solve_lm, LmOptions};

/// Clusters of table-top points (world frame), largest first. `near_hand` removes points.
pub fn table_clusters(
    points: &[Vec3],
    table: &Pose,
    near_hand: &dyn Fn(&Vec3) -> bool,
    min_points: usize,
) -> Vec<Vec<Vec3>> {
    let inv = table.inverse();
    let to_table = |p: &Vec3| inv.transform_point(&(*p).into()).coords;
    let kept: Vec<Vec3> = points
        .iter()
        .filter(|p| {
            let q = to_table(p);
            q.z >= 0.01 && q.z <= 0.4 && !near_hand(p)
        })
        .copied()
        .collect();
    // Connected components on a 1 cm grid in the table frame, largest first.
    let mut clusters = dexrig_fit::cloud::voxel_clusters(&kept, 0.01, &to_table);
    clusters.retain(|c| c.len() >= min_points);
    clusters
}

/// Drops the clusters with a point within `margin` (m) of a side or the top of the workspace
/// crop (`min`, `max`, table frame): an arm entering the workspace, never an object standing
/// on the table.
pub fn drop_boundary_clusters(
    clusters: &mut Vec<Vec<Vec3>>,
    table: &Pose,
    min: &Vec3,
    max: &Vec3,
    margin: f64,
) {
    let inv = table.inverse();
    clusters.retain(|c| {
        !c.iter().any(|p| {
            let q = inv.transform_point(&(*p).into()).coords;
            q.x - min.x < margin
                || max.x - q.x < margin
                || q.y - min.y < margin
                || max.y - q.y < margin
                || max.z - q.z < margin
        })
    });
}

/// Clusters an object is tried on.
pub const CANDIDATES: usize = 3;

/// The best of the largest [`CANDIDATES`] clusters not `taken` for `sdf`'s object: (cluster
/// index, pose), by the robust energy of [`fit_upright`].
pub fn best_cluster(
    sdf: &MeshSdf,
    table: &Pose,
    clusters: &[Vec<Vec3>],
    taken: &[bool],
) -> Option<(usize, Pose)> {
    let mut best: Option<(usize, Pose, f64)> = None;
    for (i, c) in clusters
        .iter()
        .enumerate()
        .filter(|(i, _)| !taken.get(*i).copied().unwrap_or(false))
        .take(CANDIDATES)
    {
        if let Some((pose, e)) = fit_upright(sdf, table, c) {
            if best.as_ref().is_none_or(|b| e < b.2) {
                best = Some((i, pose, e));
            }
        }
    }
    best.map(|(i, p, _)| (i, p))
}

/// The best upright pose of `sdf`'s object on the table under `cluster`, and its robust
/// energy (m²).
pub fn fit_upright(sdf: &MeshSdf, table: &Pose, cluster: &[Vec3]) -> Option<(Pose, f64)> {
    if cluster.is_empty() {
        return None;
    }
    let inv = table.inverse();
    let mut c = Vec3::zeros();
    for p in cluster {
        c += inv.transform_point(&(*p).into()).coords;
    }
    c /= cluster.len() as f64;
    let lowest = sdf
        .vertices()
        .iter()
        .map(|v| v.z)
        .fold(f64::INFINITY, f64::min);
    if !lowest.is_finite() {
        return None;
    }
    let opts = LmOptions {
        max_iterations: 15,
        ..LmOptions::default()
    };
    let mut best: Option<(Pose, f64)> = None;
    for k in 0..12 {
        let yaw = f64::from(k) * std::f64::consts::TAU / 12.0;
        let seed_table = Pose::from_parts(
            nalgebra::Translation3::new(c.x, c.y, -lowest),
            nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), yaw),
        );
        let seed = table * seed_table;
        let r = solve_lm(sdf, &seed, cluster, &opts);
        if r.energy.is_finite() && best.as_ref().is_none_or(|b| r.energy < b.1) {
            best = Some((r.pose, r.energy));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use dexrig_fit::mesh::shapes::builtin;
    use dexrig_sim::synth::SimRig;

    #[test]
    fn clusters_touching_the_workspace_boundary_are_dropped() {
        let blob = |c: Vec3| -> Vec<Vec3> {
            (0..50)
                .map(|i| c + Vec3::new(f64::from(i) * 1e-3, 0.0, 0.0))
                .collect()
        };
        let mut clusters = vec![
            blob(Vec3::new(0.0, 0.0, 0.05)),   // an object in the middle
            blob(Vec3::new(0.0, 0.33, 0.08)),  // an arm at the +y side
            blob(Vec3::new(-0.34, 0.0, 0.08)), // … at the −x side
            blob(Vec3::new(0.1, 0.1, 0.48)),   // … coming from above
        ];
        let (min, max) = (Vec3::new(-0.35, -0.35, 0.005), Vec3::new(0.35, 0.35, 0.5));
        drop_boundary_clusters(&mut clusters, &Pose::identity(), &min, &max, 0.04);
        assert_eq!(clusters.len(), 1);
        assert!(clusters[0][0].norm() < 0.1);
    }

    #[test]
    fn finds_a_box_standing_on_the_table() {
        let mesh = builtin("box").unwrap();
        let sdf = MeshSdf::new(&mesh, "box").unwrap();
        let lowest = mesh
            .vertices()
            .iter()
            .map(|v| v.z)
            .fold(f64::INFINITY, f64::min);
        let truth = Pose::from_parts(
            nalgebra::Translation3::new(0.05, -0.03, -lowest),
            nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), 0.7),
        );
        let mut rig = SimRig::dexycb_like(3);
        rig.noise = None;
        let cloud = rig.observe(&[(&mesh, truth)]);
        let clusters = table_clusters(&cloud, &Pose::identity(), &|_| false, 50);
        assert_eq!(clusters.len(), 1, "one object on the table");
        let (pose, _) = fit_upright(&sdf, &Pose::identity(), &clusters[0]).unwrap();
        let e = dexrig_fit::metrics::add_s(&sdf, &pose, &truth);
        assert!(e < 0.003, "ADD-S {e} m");
    }

    #[test]
    fn separate_objects_are_separate_clusters_and_the_hand_mask_removes_points() {
        let mesh = builtin("cylinder").unwrap();
        let lowest = mesh
            .vertices()
            .iter()
            .map(|v| v.z)
            .fold(f64::INFINITY, f64::min);
        let a = Pose::translation(-0.15, 0.0, -lowest);
        let b = Pose::translation(0.15, 0.0, -lowest);
        let mut rig = SimRig::dexycb_like(3);
        rig.noise = None;
        let cloud = rig.observe(&[(&mesh, a), (&mesh, b)]);
        let clusters = table_clusters(&cloud, &Pose::identity(), &|_| false, 50);
        assert_eq!(clusters.len(), 2);
        let masked = table_clusters(&cloud, &Pose::identity(), &|p| p.x > 0.0, 50);
        assert_eq!(masked.len(), 1);
        assert!(masked[0].iter().all(|p| p.x < 0.0));
    }

    #[test]
    fn the_object_takes_the_cluster_it_fits_not_the_largest() {
        let can = builtin("cylinder").unwrap();
        let sdf = MeshSdf::new(&can, "can").unwrap();
        let lowest = can
            .vertices()
            .iter()
            .map(|v| v.z)
            .fold(f64::INFINITY, f64::min);
        let truth = Pose::translation(0.12, 0.05, -lowest);
        // A large box lying on the table beside it: the biggest cluster, a bad fit for a can.
        let slab = dexrig_fit::mesh::shapes::box_mesh(Vec3::new(0.36, 0.24, 0.08), 0.01);
        let slab_pose = Pose::translation(-0.2, -0.05, 0.04);
        let mut rig = SimRig::dexycb_like(3);
        rig.noise = None;
        let cloud = rig.observe(&[(&can, truth), (&slab, slab_pose)]);
        let clusters = table_clusters(&cloud, &Pose::identity(), &|_| false, 50);
        assert_eq!(clusters.len(), 2);
        assert!(
            clusters[0].iter().all(|p| p.x < 0.0),
            "the slab is the largest cluster"
        );
        let (i, pose) = best_cluster(&sdf, &Pose::identity(), &clusters, &[false, false]).unwrap();
        assert_eq!(i, 1);
        let e = dexrig_fit::metrics::add_s(&sdf, &pose, &truth);
        assert!(e < 0.003, "ADD-S {e} m");
    }
}
