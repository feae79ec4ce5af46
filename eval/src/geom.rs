//! Poses, rigid transforms and cameras in the layout the rest of dexrig records.
//!
//! * A pose is `[qx, qy, qz, qw, tx, ty, tz]` ([`Pose7`]): `T_a_b` maps frame `b` to frame
//!   `a` (`x_a = R x_b + t`), translation in metres, quaternion xyzw (normalised here, so a
//!   slightly unnormalised recording is fine).
//! * A camera ([`CameraSpec`]) is a pinhole in the OpenCV optical frame (x right, y down,
//!   z forward); pixel (u, v) is column u, row v, with its centre at the integer coordinates
//!   (the convention of BOP's `K` and of `dexrig_fit::render`).

use serde::{Deserialize, Serialize};

use crate::EvalError;

/// `[qx, qy, qz, qw, tx, ty, tz]`: a rigid transform, quaternion xyzw, translation in metres.
pub type Pose7 = [f64; 7];

/// A 3-vector (m unless a name says otherwise).
pub type V3 = [f64; 3];

/// A 3×3 matrix, row-major (`m[row][col]`).
pub type M3 = [[f64; 3]; 3];

/// The identity rotation.
pub const IDENTITY: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A rigid transform `x ↦ R x + t` (R a rotation, t in metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Rotation, row-major.
    pub r: M3,
    /// Translation (m).
    pub t: V3,
}

impl Rigid {
    /// The identity.
    pub const IDENTITY: Rigid = Rigid {
        r: IDENTITY,
        t: [0.0; 3],
    };

    /// From a [`Pose7`]: the quaternion is normalised first (`q / |q|`), then turned into a
    /// matrix with the standard formula. Errors on non-finite numbers or a zero quaternion.
    pub fn from_pose7(p: &Pose7) -> Result<Self, EvalError> {
        if p.iter().any(|v| !v.is_finite()) {
            return Err(EvalError::InvalidPose(format!("non-finite pose {p:?}")));
        }
        let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + p[3] * p[3]).sqrt();
        if n < 1e-12 {
            return Err(EvalError::InvalidPose(format!("zero quaternion in {p:?}")));
        }
        let (x, y, z, w) = (p[0] / n, p[1] / n, p[2] / n, p[3] / n);
        let r = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - z * w),
                2.0 * (x * z + y * w),
            ],
            [
                2.0 * (x * y + z * w),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - x * w),
            ],
            [
                2.0 * (x * z - y * w),
                2.0 * (y * z + x * w),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        Ok(Self {
            r,
            t: [p[4], p[5], p[6]],
        })
    }

    /// `R p + t`.
    #[inline]
    pub fn apply(&self, p: &V3) -> V3 {
        add(&mat_vec(&self.r, p), &self.t)
    }

    /// The inverse `x ↦ Rᵀ (x − t)`.
    pub fn inverse(&self) -> Self {
        let rt = transpose(&self.r);
        let t = mat_vec(&rt, &self.t);
        Self {
            r: rt,
            t: [-t[0], -t[1], -t[2]],
        }
    }

    /// `self · other` (apply `other` first).
    pub fn compose(&self, other: &Rigid) -> Rigid {
        Rigid {
            r: mat_mul(&self.r, &other.r),
            t: add(&mat_vec(&self.r, &other.t), &self.t),
        }
    }
}

/// A pinhole depth camera as recorded: intrinsics (px) and `T_world_camera`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraSpec {
    /// Serial (matches the depth images' `serial`).
    pub serial: String,
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// `T_world_camera` (camera optical frame → world), [`Pose7`] layout.
    #[serde(rename = "T_world_camera")]
    pub t_world_camera: Pose7,
}

impl CameraSpec {
    /// `T_world_camera` as a [`Rigid`].
    pub fn world_from_camera(&self) -> Result<Rigid, EvalError> {
        Rigid::from_pose7(&self.t_world_camera)
    }

    /// `T_camera_object = T_world_camera⁻¹ · T_world_object`.
    pub fn camera_from_object(&self, world_from_object: &Rigid) -> Result<Rigid, EvalError> {
        Ok(self
            .world_from_camera()?
            .inverse()
            .compose(world_from_object))
    }

    /// Projects a camera-frame point as bop_toolkit's `misc.project_pts` does
    /// (`K [R|t] p`, divided by its third row): `u = (fx X + cx Z) / Z`, `v = (fy Y + cy Z) / Z`.
    #[inline]
    pub fn project(&self, p: &V3) -> [f64; 2] {
        [
            (self.fx * p[0] + self.cx * p[2]) / p[2],
            (self.fy * p[1] + self.cy * p[2]) / p[2],
        ]
    }

    /// Checks the intrinsics are usable.
    pub fn validate(&self) -> Result<(), EvalError> {
        let ok = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite())
            && self.fx > 0.0
            && self.fy > 0.0
            && self.width > 0
            && self.height > 0;
        if !ok {
            return Err(EvalError::InvalidCamera(self.serial.clone()));
        }
        self.world_from_camera().map(|_| ())
    }
}

/// `a + b`.
#[inline]
pub fn add(a: &V3, b: &V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `a − b`.
#[inline]
pub fn sub(a: &V3, b: &V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `|a − b|²`, summed x, y, z in that order (the kd-tree and the brute force use this one
/// formula, so they agree bit for bit).
#[inline]
pub fn dist2(a: &V3, b: &V3) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

/// `M v`.
#[inline]
pub fn mat_vec(m: &M3, v: &V3) -> V3 {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// `A B`.
pub fn mat_mul(a: &M3, b: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    out
}

/// `Mᵀ`.
pub fn transpose(m: &M3) -> M3 {
    [
        [m[0][0], m[1][0], m[2][0]],
        [m[0][1], m[1][1], m[2][1]],
        [m[0][2], m[1][2], m[2][2]],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_is_normalised_and_matches_axis_angle() {
        // 90° about z, quaternion scaled by 3 (unnormalised).
        let s = std::f64::consts::FRAC_PI_4.sin() * 3.0;
        let c = std::f64::consts::FRAC_PI_4.cos() * 3.0;
        let r = Rigid::from_pose7(&[0.0, 0.0, s, c, 1.0, 2.0, 3.0]).unwrap();
        let p = r.apply(&[1.0, 0.0, 0.0]);
        assert!(
            (p[0] - 1.0).abs() < 1e-12 && (p[1] - 3.0).abs() < 1e-12,
            "{p:?}"
        );
        let back = r.inverse().apply(&p);
        assert!(dist2(&back, &[1.0, 0.0, 0.0]) < 1e-24);
        assert!(Rigid::from_pose7(&[0.0; 7]).is_err());
        assert!(Rigid::from_pose7(&[0.0, 0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn compose_applies_right_first() {
        let a = Rigid::from_pose7(&[0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0]).unwrap();
        let h = std::f64::consts::FRAC_PI_4;
        let b = Rigid::from_pose7(&[h.sin(), 0.0, 0.0, h.cos(), 0.0, 0.0, 0.0]).unwrap();
        let p = a.compose(&b).apply(&[0.0, 1.0, 0.0]);
        // b: 90° about x sends y to z; then a translates by x.
        assert!(dist2(&p, &[1.0, 0.0, 1.0]) < 1e-24, "{p:?}");
    }
}
