//! The point-pair feature (Drost et al. 2010) of two oriented points, its quantisation, and the
//! α angle that turns a model pair onto a scene pair about the first point's normal.
//!
//! `F(m1, m2) = (‖d‖, ∠(n1, d), ∠(n2, d), ∠(n1, n2))` with `d = m2 − m1`; distances in metres,
//! angles in radians in `[0, π]`.

use crate::math::{Pose, Vec3};
use nalgebra::{Rotation3, Translation3, UnitQuaternion};

/// The continuous feature: distance (m) and three angles (rad).
pub fn ppf(p1: &Vec3, n1: &Vec3, p2: &Vec3, n2: &Vec3) -> Option<[f64; 4]> {
    let d = p2 - p1;
    let len = d.norm();
    if len.is_nan() || len <= 1e-9 {
        return None;
    }
    let dn = d / len;
    Some([len, angle(n1, &dn), angle(n2, &dn), angle(n1, n2)])
}

/// The angle between two unit vectors, robust near 0 and π.
fn angle(a: &Vec3, b: &Vec3) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// Quantisation steps: the distance step (m) and the angle bins over `[0, π]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantiser {
    /// Distance step (m).
    pub dist_step: f64,
    /// Bins over `[0, π]` for each of the three angles.
    pub angle_bins: u32,
    /// Distance bins kept (features longer than `dist_bins × dist_step` are dropped).
    pub dist_bins: u32,
}

impl Quantiser {
    /// The continuous bin coordinates of a feature (each in `[0, bins)`).
    pub fn coords(&self, f: &[f64; 4]) -> Option<[f64; 4]> {
        let a = f64::from(self.angle_bins) / std::f64::consts::PI;
        let c = [
            f[0] / self.dist_step,
            (f[1] * a).min(f64::from(self.angle_bins) - 1e-9),
            (f[2] * a).min(f64::from(self.angle_bins) - 1e-9),
            (f[3] * a).min(f64::from(self.angle_bins) - 1e-9),
        ];
        (c[0] < f64::from(self.dist_bins) && c.iter().all(|v| v.is_finite() && *v >= 0.0))
            .then_some(c)
    }

    /// The key of integer bin coordinates.
    pub fn key(&self, b: [u32; 4]) -> u32 {
        let n = self.angle_bins;
        ((b[0] * n + b[1]) * n + b[2]) * n + b[3]
    }

    /// Number of keys.
    pub fn key_count(&self) -> usize {
        self.dist_bins as usize * (self.angle_bins as usize).pow(3)
    }

    /// The key of a feature's own bin.
    pub fn key_of(&self, f: &[f64; 4]) -> Option<u32> {
        let c = self.coords(f)?;
        Some(self.key(c.map(|v| v as u32)))
    }

    /// The keys of a feature's bin and of the neighbour bins it lies near (Vidal et al.'s
    /// spreading against quantisation noise): along each dimension, the neighbour on the side
    /// of the nearer boundary when the feature lies within a quarter bin of it. 1 to 16 keys,
    /// written to `out` (cleared first).
    pub fn spread_keys(&self, f: &[f64; 4], out: &mut Vec<u32>) {
        out.clear();
        let Some(c) = self.coords(f) else {
            return;
        };
        let lim = [
            self.dist_bins,
            self.angle_bins,
            self.angle_bins,
            self.angle_bins,
        ];
        let mut opts: [[Option<u32>; 2]; 4] = [[None; 2]; 4];
        for i in 0..4 {
            let b = c[i] as u32;
            let frac = c[i] - f64::from(b);
            opts[i][0] = Some(b);
            opts[i][1] = if frac < 0.25 && b > 0 {
                Some(b - 1)
            } else if frac > 0.75 && b + 1 < lim[i] {
                Some(b + 1)
            } else {
                None
            };
        }
        for a in opts[0].iter().flatten() {
            for b in opts[1].iter().flatten() {
                for c in opts[2].iter().flatten() {
                    for d in opts[3].iter().flatten() {
                        out.push(self.key([*a, *b, *c, *d]));
                    }
                }
            }
        }
    }
}

/// The transform that moves `p` to the origin and turns `n` onto +x (`T_g_local`).
pub fn to_canonical(p: &Vec3, n: &Vec3) -> Pose {
    let x = Vec3::x();
    let r = UnitQuaternion::rotation_between(n, &x).unwrap_or_else(|| {
        // n = −x: half a turn about y.
        UnitQuaternion::from_axis_angle(&Vec3::y_axis(), std::f64::consts::PI)
    });
    let t = -(r * p);
    Pose::from_parts(Translation3::from(t), r)
}

/// The angle (rad, in `(−π, π]`) of `p2` about +x once `(p1, n1)` is canonical
/// (`to_canonical`): the α of Drost et al.
pub fn alpha(canon: &Pose, p2: &Vec3) -> f64 {
    let q = canon.transform_point(&(*p2).into());
    q.z.atan2(q.y)
}

/// The object pose `T_scene_model` that puts the model pair on the scene pair, from both
/// canonical transforms and `α = α_m − α_s`: `T_s⁻¹ · R_x(α) · T_m`.
pub fn pose_from_alpha(canon_scene: &Pose, canon_model: &Pose, alpha: f64) -> Pose {
    let rx = Rotation3::from_axis_angle(&Vec3::x_axis(), -alpha);
    let rx = Pose::from_parts(Translation3::identity(), UnitQuaternion::from(rx));
    canon_scene.inverse() * rx * canon_model
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_feature_is_invariant_under_a_rigid_motion() {
        let (p1, n1) = (Vec3::new(0.1, 0.0, 0.0), Vec3::new(0.0, 0.0, 1.0));
        let (p2, n2) = (
            Vec3::new(0.0, 0.05, 0.02),
            Vec3::new(1.0, 1.0, 0.0).normalize(),
        );
        let f = ppf(&p1, &n1, &p2, &n2).unwrap();
        let t = Pose::from_parts(
            Translation3::new(0.3, -0.2, 1.0),
            UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0),
        );
        let g = ppf(
            &t.transform_point(&p1.into()).coords,
            &(t.rotation * n1),
            &t.transform_point(&p2.into()).coords,
            &(t.rotation * n2),
        )
        .unwrap();
        for i in 0..4 {
            assert!((f[i] - g[i]).abs() < 1e-12, "{f:?} vs {g:?}");
        }
        assert!((f[0] - (p2 - p1).norm()).abs() < 1e-15);
        assert!((f[3] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(ppf(&p1, &n1, &p1, &n2).is_none(), "a point with itself");
    }

    #[test]
    fn quantisation_keys_are_distinct_and_spreading_adds_the_near_neighbour() {
        let q = Quantiser {
            dist_step: 0.01,
            angle_bins: 30,
            dist_bins: 20,
        };
        let mut seen = std::collections::BTreeSet::new();
        for a in 0..20 {
            for b in 0..30 {
                for c in [0, 7, 29] {
                    for d in [0, 29] {
                        assert!(seen.insert(q.key([a, b, c, d])));
                        assert!((q.key([a, b, c, d]) as usize) < q.key_count());
                    }
                }
            }
        }
        let step = std::f64::consts::PI / 30.0;
        // Mid-bin in every dimension: one key.
        let mid = [0.055, 5.5 * step, 10.5 * step, 20.5 * step];
        let mut keys = Vec::new();
        q.spread_keys(&mid, &mut keys);
        assert_eq!(keys, vec![q.key([5, 5, 10, 20])]);
        // Near the upper edge in distance, the lower edge in the first angle: four keys.
        let edge = [0.0595, 5.1 * step, 10.5 * step, 20.5 * step];
        q.spread_keys(&edge, &mut keys);
        keys.sort_unstable();
        let mut want = vec![
            q.key([5, 5, 10, 20]),
            q.key([6, 5, 10, 20]),
            q.key([5, 4, 10, 20]),
            q.key([6, 4, 10, 20]),
        ];
        want.sort_unstable();
        assert_eq!(keys, want);
        // Too long: no key.
        q.spread_keys(&[0.25, 0.1, 0.1, 0.1], &mut keys);
        assert!(keys.is_empty());
    }

    #[test]
    fn alpha_and_the_canonical_frames_recover_a_rigid_motion() {
        let (m1, n1) = (
            Vec3::new(0.02, 0.01, -0.03),
            Vec3::new(0.3, -0.5, 0.8).normalize(),
        );
        let m2 = Vec3::new(-0.04, 0.05, 0.01);
        for (roll, pitch, yaw) in [(0.0, 0.0, 0.0), (0.4, -1.1, 2.0), (3.0, 0.2, -2.9)] {
            let t = Pose::from_parts(
                Translation3::new(0.3, -0.2, 1.0),
                UnitQuaternion::from_euler_angles(roll, pitch, yaw),
            );
            let s1 = t.transform_point(&m1.into()).coords;
            let sn1 = t.rotation * n1;
            let s2 = t.transform_point(&m2.into()).coords;
            let cm = to_canonical(&m1, &n1);
            let cs = to_canonical(&s1, &sn1);
            // The canonical frames map the points onto +x's origin and the normals onto +x.
            assert!(cm.transform_point(&m1.into()).coords.norm() < 1e-12);
            assert!((cs.rotation * sn1 - Vec3::x()).norm() < 1e-12);
            let a = alpha(&cm, &m2) - alpha(&cs, &s2);
            let got = pose_from_alpha(&cs, &cm, a);
            assert!(
                (got.translation.vector - t.translation.vector).norm() < 1e-9
                    && got.rotation.angle_to(&t.rotation) < 1e-9,
                "{got:?} vs {t:?}"
            );
        }
        // n = −x takes the half-turn branch.
        let c = to_canonical(&Vec3::zeros(), &(-Vec3::x()));
        assert!((c.rotation * (-Vec3::x()) - Vec3::x()).norm() < 1e-12);
    }
}
