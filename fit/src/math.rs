//! Math types and the SE(3) conventions used everywhere in the fitting core.
//!
//! * Scalars are `f64`; lengths are metres, angles radians, unless a name says otherwise.
//! * A pose `T_a_b` (type [`Pose`]) maps coordinates in frame `b` to frame `a`:
//!   `x_a = T_a_b · x_b`. An object pose is `T_world_object` (or `T_camera_object`).
//! * **Twist convention.** Pose updates are *body* (object-frame) twists
//!   `ξ = (v, ω) ∈ R⁶`, translation first, applied on the right:
//!   `T ⊕ ξ = T · [exp(ω^) | v]`, i.e. a point `x` of the object moves to
//!   `R (exp(ω^) x + v) + t`. At `ξ = 0` this has the same first derivative as the SE(3)
//!   exponential, so Jacobians are `∂(T⊕ξ)x/∂ξ = R [ I | −[x]× ]`.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3, Vector6};

/// A 3-vector in metres (frame given by context).
pub type Vec3 = Vector3<f64>;
/// A rigid transform `T_a_b` (see the module docs).
pub type Pose = Isometry3<f64>;
/// A body twist `(v, ω)`: translation (m) first, then rotation vector (rad).
pub type Twist = Vector6<f64>;

/// The skew-symmetric matrix `[w]×` with `[w]× x = w × x`.
pub fn hat(w: &Vec3) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Applies a body twist: `T ⊕ ξ = T · [exp(ω^) | v]` (see the module docs).
pub fn retract(pose: &Pose, xi: &Twist) -> Pose {
    let v = Vec3::new(xi[0], xi[1], xi[2]);
    let w = Vec3::new(xi[3], xi[4], xi[5]);
    let delta = Isometry3::from_parts(Translation3::from(v), UnitQuaternion::from_scaled_axis(w));
    renormalized(&(pose * delta))
}

/// The same pose with its quaternion re-normalised. nalgebra's `UnitQuaternion` products do
/// not renormalise, and a norm error feeds back through repeated compositions (a tracker's
/// velocity `T_{k-1}⁻¹ T_k` applied every frame doubles it each frame), so every composition
/// that is iterated goes through this.
pub fn renormalized(pose: &Pose) -> Pose {
    Isometry3::from_parts(
        pose.translation,
        UnitQuaternion::new_normalize(pose.rotation.into_inner()),
    )
}

/// The body twist `ξ` with `a ⊕ ξ = b` for this module's retraction (exact inverse of
/// [`retract`]): `v = translation of a⁻¹b`, `ω = log(rotation of a⁻¹b)`.
pub fn local_difference(a: &Pose, b: &Pose) -> Twist {
    let d = a.inverse() * b;
    let v = d.translation.vector;
    let w = d.rotation.scaled_axis();
    Twist::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

/// Angle (rad) of the relative rotation between two poses.
pub fn rotation_angle_between(a: &Pose, b: &Pose) -> f64 {
    a.rotation.angle_to(&b.rotation)
}

/// Distance (m) between the translations of two poses.
pub fn translation_distance(a: &Pose, b: &Pose) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

/// Builds a pose from a row-major 3×3 rotation and a translation (m). The rotation is
/// re-orthonormalised (nearest rotation), so slightly noisy input is accepted.
pub fn pose_from_rt(r_row_major: &[f64; 9], t: &Vec3) -> Pose {
    let m = Matrix3::from_row_slice(r_row_major);
    Isometry3::from_parts(Translation3::from(*t), nearest_rotation(&m))
}

/// The rotation nearest to `m` (Frobenius norm; from its SVD, `U·diag(1, 1, ±1)·Vᵀ`), for any
/// angle. (`Rotation3::from_matrix` iterates from the identity and does not reach rotations
/// near 180° from it, such as a camera looking down at a table: it returns a rotation π off.)
/// A degenerate `m` gives the identity.
pub fn nearest_rotation(m: &Matrix3<f64>) -> UnitQuaternion<f64> {
    let svd = m.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return UnitQuaternion::identity();
    };
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * v_t;
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r))
}

/// Row-major 3×3 rotation of a pose.
pub fn rotation_row_major(pose: &Pose) -> [f64; 9] {
    let m = pose.rotation.to_rotation_matrix();
    let m = m.matrix();
    [
        m[(0, 0)],
        m[(0, 1)],
        m[(0, 2)],
        m[(1, 0)],
        m[(1, 1)],
        m[(1, 2)],
        m[(2, 0)],
        m[(2, 1)],
        m[(2, 2)],
    ]
}

/// A pose looking from `eye` at `target` in OpenCV camera convention (x right, y down,
/// z forward), `up` being the world's up direction. Returns `T_world_camera`.
pub fn look_at(eye: &Vec3, target: &Vec3, up: &Vec3) -> Pose {
    let z = (target - eye).normalize();
    let mut x = z.cross(up);
    if x.norm() < 1e-9 {
        x = z.cross(&Vec3::x());
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let m = Matrix3::from_columns(&[x, y, z]);
    let rot = nalgebra::Rotation3::from_matrix_unchecked(m);
    Isometry3::from_parts(
        Translation3::from(*eye),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retract_then_difference_round_trips() {
        let a = Pose::new(Vec3::new(0.1, -0.2, 0.5), Vec3::new(0.3, 0.1, -0.2));
        let xi = Twist::new(0.01, -0.02, 0.03, 0.1, -0.05, 0.2);
        let b = retract(&a, &xi);
        let back = local_difference(&a, &b);
        assert!((back - xi).norm() < 1e-12, "{back:?}");
    }

    #[test]
    fn repeated_composition_stays_unit() {
        let mut p = Pose::new(Vec3::new(0.1, 0.2, 0.3), Vec3::new(0.3, 0.2, 1.1));
        let xi = Twist::new(1e-3, 0.0, 0.0, 0.01, -0.02, 0.03);
        for _ in 0..100_000 {
            p = retract(&p, &xi);
        }
        assert!((p.rotation.quaternion().norm() - 1.0).abs() < 1e-14);
    }

    #[test]
    fn look_at_points_z_at_target() {
        let eye = Vec3::new(1.0, 0.5, 0.8);
        let target = Vec3::new(0.0, 0.1, 0.0);
        let t = look_at(&eye, &target, &Vec3::z());
        let z_world = t.rotation * Vec3::z();
        assert!((z_world - (target - eye).normalize()).norm() < 1e-12);
        // Camera y (down in the image) points against world up.
        assert!((t.rotation * Vec3::y()).z < 0.0);
    }
}
