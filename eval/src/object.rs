//! Object models, symmetry sets, and the per-pose object errors: ADD, ADD-S, MSSD, MSPD.
//!
//! All poses here are world-frame `T_world_object` ([`Rigid`]); ADD, ADD-S and MSSD do not
//! depend on the frame (both poses move together), MSPD is computed in each camera.

use serde::{Deserialize, Serialize};

use crate::geom::{dist2, mat_mul, mat_vec, sub, CameraSpec, Rigid, IDENTITY, M3, V3};
use crate::kdtree::{brute_nearest_d2, KdTree};
use crate::EvalError;

/// bop_toolkit's `max_sym_disc_step` (`scripts/eval_calc_errors.py`, `eval_bop19_pose.py`):
/// the vertex furthest from a continuous symmetry axis travels at most this fraction of the
/// diameter between consecutive discretised rotations, giving `ceil(π / 0.01) = 315` steps.
pub const BOP_MAX_SYM_DISC_STEP: f64 = 0.01;

/// Most discrete symmetries one object may list ([`checked_symmetry_transformations`],
/// BOP's `symmetries_discrete`): 64. BOP's datasets list at most a few per object (a box: 3, a
/// T-LESS part: up to 11).
pub const MAX_DISCRETE_SYMMETRIES: usize = 64;

/// Most continuous symmetries one object may list (BOP's `symmetries_continuous`): 3, one
/// per axis of space (BOP's datasets list at most 1). Each is discretised into 315
/// rotations, so this bounds the work of every later error.
pub const MAX_CONTINUOUS_SYMMETRIES: usize = 3;

/// Most symmetry transformations an object may have, the identity included: 2048 (a
/// cylinder with its flip is 630, 3 continuous axes 945). Every MSSD and MSPD takes a
/// minimum over all of them for every model point, so this bounds the evaluation's work per
/// frame; [`checked_symmetry_transformations`] refuses more before making any, and
/// [`PreparedModel::new`] refuses a model with more.
pub const MAX_SYMMETRY_TRANSFORMATIONS: usize = 2048;

/// How far a symmetry's rotation part may be from a rotation: the largest entry of
/// `R Rᵀ − I` and `|det R − 1|` (BOP's models_info lists them to 6 digits or more).
pub const SYMMETRY_ROTATION_TOLERANCE: f64 = 1e-3;

/// Why `s` is not a rigid motion (`None` when it is): the rotation part finite, orthonormal
/// with determinant +1 within [`SYMMETRY_ROTATION_TOLERANCE`], the translation finite. A
/// scaling (2·I), a reflection or a shear is not a symmetry of anything.
pub fn not_rigid(s: &Symmetry) -> Option<String> {
    if let Some(v) = s.r.iter().flatten().find(|v| !v.is_finite()) {
        return Some(format!("its rotation part holds {v}"));
    }
    if let Some(v) = s.t.iter().find(|v| !v.is_finite()) {
        return Some(format!("its translation holds {v}"));
    }
    let rrt = mat_mul(&s.r, &transpose(&s.r));
    let mut ortho = 0.0_f64;
    for (i, row) in rrt.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            ortho = ortho.max((v - IDENTITY[i][j]).abs());
        }
    }
    if ortho.is_nan() || ortho > SYMMETRY_ROTATION_TOLERANCE {
        return Some(format!(
            "its rotation part is not orthonormal (R Rᵀ differs from I by {ortho:.3e}; \
             tolerance {SYMMETRY_ROTATION_TOLERANCE:e}): not a rigid motion"
        ));
    }
    let det = det3(&s.r);
    if det.is_nan() || (det - 1.0).abs() > SYMMETRY_ROTATION_TOLERANCE {
        return Some(format!(
            "its rotation part has determinant {det:.6}, not +1 (a reflection): not a rigid \
             motion"
        ));
    }
    None
}

fn transpose(m: &M3) -> M3 {
    let mut t = [[0.0; 3]; 3];
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            t[j][i] = *v;
        }
    }
    t
}

fn det3(m: &M3) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// One symmetry transformation of an object, in its own frame: `x ↦ R x + t` (t in metres)
/// maps the model onto itself. JSON: `{"R": [[3]×3], "t": [3]}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Symmetry {
    /// Rotation, row-major.
    #[serde(rename = "R")]
    pub r: M3,
    /// Translation (m).
    pub t: V3,
}

impl Symmetry {
    /// The identity transformation.
    pub const IDENTITY: Symmetry = Symmetry {
        r: IDENTITY,
        t: [0.0; 3],
    };

    fn rigid(&self) -> Rigid {
        Rigid {
            r: self.r,
            t: self.t,
        }
    }
}

/// A continuous rotational symmetry: about `axis` (any length, normalised) through `offset`
/// (object frame, m) — bop_toolkit's `symmetries_continuous` entry (`axis`, `offset`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContinuousSymmetry {
    /// Axis direction.
    pub axis: V3,
    /// A point on the axis (m).
    pub offset: V3,
}

/// An object model for evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectModel {
    /// Mesh vertices in the object frame (m): the points of ADD, ADD-S, MSSD and MSPD.
    pub points: Vec<V3>,
    /// Triangles (indices into `points`), for VSD's depth rendering.
    pub faces: Vec<[u32; 3]>,
    /// Diameter (m): the largest distance between two vertices ([`diameter_m`]).
    pub diameter_m: f64,
    /// Symmetry transformations, the identity included (see [`symmetries_none`],
    /// [`symmetries_discrete`], [`symmetry_transformations`]).
    pub symmetries: Vec<Symmetry>,
}

/// The largest distance between two of `points` (m): bop_toolkit `misc.calc_pts_diameter`
/// (exact, O(n²); 8k vertices take a few tens of milliseconds). 0 for fewer than two points.
pub fn diameter_m(points: &[V3]) -> f64 {
    let mut best = 0.0_f64;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            let d = dist2(a, b);
            if d > best {
                best = d;
            }
        }
    }
    best.sqrt()
}

/// No symmetry: just the identity.
pub fn symmetries_none() -> Vec<Symmetry> {
    vec![Symmetry::IDENTITY]
}

/// The identity followed by the given discrete symmetries (bop_toolkit's
/// `symmetries_discrete`, without continuous ones).
pub fn symmetries_discrete(list: &[Symmetry]) -> Vec<Symmetry> {
    symmetry_transformations(list, &[], BOP_MAX_SYM_DISC_STEP)
}

/// A continuous symmetry about `axis` through `point` (object frame, m), discretised as
/// bop_toolkit does with its default step ([`BOP_MAX_SYM_DISC_STEP`]: 315 rotations, the
/// identity first).
pub fn symmetries_continuous(axis: V3, point: V3) -> Vec<Symmetry> {
    symmetry_transformations(
        &[],
        &[ContinuousSymmetry {
            axis,
            offset: point,
        }],
        BOP_MAX_SYM_DISC_STEP,
    )
}

/// bop_toolkit `misc.get_symmetry_transformations`: the identity plus `discrete`; each
/// continuous symmetry discretised into `ceil(π / max_sym_disc_step)` rotations by
/// `i · 2π / count` (`R = transform.rotation_matrix(angle, axis)`, `t = −R·offset + offset`);
/// then every discrete one (identity included) composed with every discretised continuous
/// one, `R = R_cont R_disc`, `t = R_cont t_disc + t_cont` (or the discrete ones alone when
/// there is no continuous symmetry). Unchecked: input from a file goes through
/// [`checked_symmetry_transformations`] (its counts and step are capped, each symmetry rigid).
pub fn symmetry_transformations(
    discrete: &[Symmetry],
    continuous: &[ContinuousSymmetry],
    max_sym_disc_step: f64,
) -> Vec<Symmetry> {
    let mut disc = vec![Symmetry::IDENTITY];
    disc.extend_from_slice(discrete);
    let mut cont = Vec::new();
    for c in continuous {
        let count = (std::f64::consts::PI / max_sym_disc_step).ceil() as usize;
        let step = 2.0 * std::f64::consts::PI / count as f64;
        for i in 0..count {
            let r = rotation_about(i as f64 * step, &c.axis);
            let ro = mat_vec(&r, &c.offset);
            cont.push(Symmetry {
                r,
                t: [
                    -ro[0] + c.offset[0],
                    -ro[1] + c.offset[1],
                    -ro[2] + c.offset[2],
                ],
            });
        }
    }
    if cont.is_empty() {
        return disc;
    }
    let mut out = Vec::with_capacity(disc.len() * cont.len());
    for d in &disc {
        for c in &cont {
            let rt = mat_vec(&c.r, &d.t);
            out.push(Symmetry {
                r: mat_mul(&c.r, &d.r),
                t: [rt[0] + c.t[0], rt[1] + c.t[1], rt[2] + c.t[2]],
            });
        }
    }
    out
}

/// [`symmetry_transformations`] after checking its input, so no input can make it hang or
/// allocate without bound: at most [`MAX_DISCRETE_SYMMETRIES`] discrete symmetries, each a
/// rigid motion ([`not_rigid`]); at most [`MAX_CONTINUOUS_SYMMETRIES`] continuous ones, each
/// with a finite non-zero axis and a finite offset; `max_sym_disc_step` in `(0, π]` giving at
/// most [`MAX_SYMMETRY_TRANSFORMATIONS`] rotations; and at most
/// [`MAX_SYMMETRY_TRANSFORMATIONS`] transformations in all (counted before any is made).
///
/// # Errors
/// [`EvalError::InvalidModel`] naming the entry (`symmetries_discrete[3]`) and what is wrong.
pub fn checked_symmetry_transformations(
    discrete: &[Symmetry],
    continuous: &[ContinuousSymmetry],
    max_sym_disc_step: f64,
) -> Result<Vec<Symmetry>, EvalError> {
    let bad = |m: String| Err(EvalError::InvalidModel(m));
    if discrete.len() > MAX_DISCRETE_SYMMETRIES {
        return bad(format!(
            "{} symmetries_discrete; at most {MAX_DISCRETE_SYMMETRIES} \
             (MAX_DISCRETE_SYMMETRIES)",
            discrete.len()
        ));
    }
    if continuous.len() > MAX_CONTINUOUS_SYMMETRIES {
        return bad(format!(
            "{} symmetries_continuous; at most {MAX_CONTINUOUS_SYMMETRIES} \
             (MAX_CONTINUOUS_SYMMETRIES)",
            continuous.len()
        ));
    }
    for (i, d) in discrete.iter().enumerate() {
        if let Some(why) = not_rigid(d) {
            return bad(format!("symmetries_discrete[{i}]: {why}"));
        }
    }
    for (i, c) in continuous.iter().enumerate() {
        let n2: f64 = c.axis.iter().map(|v| v * v).sum();
        if !(n2.is_finite() && n2 > 0.0) {
            return bad(format!(
                "symmetries_continuous[{i}]: axis {:?} is not a finite non-zero direction",
                c.axis
            ));
        }
        if c.offset.iter().any(|v| !v.is_finite()) {
            return bad(format!(
                "symmetries_continuous[{i}]: offset {:?} is not finite",
                c.offset
            ));
        }
    }
    let steps = if continuous.is_empty() {
        1.0
    } else {
        let count = (std::f64::consts::PI / max_sym_disc_step).ceil();
        if !(max_sym_disc_step > 0.0 && count.is_finite() && count >= 1.0) {
            return bad(format!(
                "max_sym_disc_step {max_sym_disc_step}: give a step in (0, π]"
            ));
        }
        count * continuous.len() as f64
    };
    let total = (discrete.len() + 1) as f64 * steps;
    if total > MAX_SYMMETRY_TRANSFORMATIONS as f64 {
        return bad(format!(
            "{} discrete and {} continuous symmetries make {total} transformations; at most \
             {MAX_SYMMETRY_TRANSFORMATIONS} (MAX_SYMMETRY_TRANSFORMATIONS)",
            discrete.len(),
            continuous.len()
        ));
    }
    Ok(symmetry_transformations(
        discrete,
        continuous,
        max_sym_disc_step,
    ))
}

/// bop_toolkit `transform.rotation_matrix(angle, direction)[:3, :3]` (Rodrigues:
/// `cos·I + (1 − cos)·d dᵀ + sin·[d]×`, d normalised).
pub fn rotation_about(angle: f64, direction: &V3) -> M3 {
    let n =
        (direction[0] * direction[0] + direction[1] * direction[1] + direction[2] * direction[2])
            .sqrt();
    let d = [direction[0] / n, direction[1] / n, direction[2] / n];
    let (s, c) = angle.sin_cos();
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = d[i] * d[j] * (1.0 - c) + if i == j { c } else { 0.0 };
        }
    }
    let ds = [d[0] * s, d[1] * s, d[2] * s];
    r[0][1] -= ds[2];
    r[0][2] += ds[1];
    r[1][0] += ds[2];
    r[1][2] -= ds[0];
    r[2][0] -= ds[1];
    r[2][1] += ds[0];
    r
}

/// A validated model with its kd-tree built, for evaluating many poses.
#[derive(Debug, Clone)]
pub struct PreparedModel<'a> {
    /// The model.
    pub model: &'a ObjectModel,
    tree: KdTree,
    syms: Vec<Rigid>,
    /// Vertices as `dexrig_fit` vectors (for the renderer).
    pub(crate) render_vertices: Vec<nalgebra::Vector3<f64>>,
}

impl<'a> PreparedModel<'a> {
    /// Validates the model (finite points, at least one, faces in range, a positive finite
    /// diameter, 1 to [`MAX_SYMMETRY_TRANSFORMATIONS`] symmetries, each a rigid motion
    /// ([`not_rigid`])) and builds the kd-tree of its points.
    pub fn new(model: &'a ObjectModel) -> Result<Self, EvalError> {
        if model.points.is_empty() {
            return Err(EvalError::InvalidModel("no points".into()));
        }
        if model.points.iter().flatten().any(|v| !v.is_finite()) {
            return Err(EvalError::InvalidModel("non-finite point".into()));
        }
        let n = model.points.len();
        if model.faces.iter().flatten().any(|&i| i as usize >= n) {
            return Err(EvalError::InvalidModel("face index out of range".into()));
        }
        if !(model.diameter_m.is_finite() && model.diameter_m > 0.0) {
            return Err(EvalError::InvalidModel(format!(
                "diameter {} m",
                model.diameter_m
            )));
        }
        if model.symmetries.is_empty() {
            return Err(EvalError::InvalidModel(
                "no symmetries (the identity must be listed)".into(),
            ));
        }
        if model
            .symmetries
            .iter()
            .any(|s| s.r.iter().flatten().chain(&s.t).any(|v| !v.is_finite()))
        {
            return Err(EvalError::InvalidModel("non-finite symmetry".into()));
        }
        if model.symmetries.len() > MAX_SYMMETRY_TRANSFORMATIONS {
            return Err(EvalError::InvalidModel(format!(
                "{} symmetry transformations; at most {MAX_SYMMETRY_TRANSFORMATIONS} \
                 (MAX_SYMMETRY_TRANSFORMATIONS)",
                model.symmetries.len()
            )));
        }
        for (i, s) in model.symmetries.iter().enumerate() {
            if let Some(why) = not_rigid(s) {
                return Err(EvalError::InvalidModel(format!("symmetry {i}: {why}")));
            }
        }
        Ok(Self {
            model,
            tree: KdTree::new(&model.points),
            syms: model.symmetries.iter().map(Symmetry::rigid).collect(),
            render_vertices: model
                .points
                .iter()
                .map(|p| nalgebra::Vector3::new(p[0], p[1], p[2]))
                .collect(),
        })
    }

    /// ADD (m), [`add_m`].
    pub fn add_m(&self, est: &Rigid, gt: &Rigid) -> f64 {
        add_m(&self.model.points, est, gt)
    }

    /// ADD-S (m), [`add_s_m`] through the kd-tree.
    pub fn add_s_m(&self, est: &Rigid, gt: &Rigid) -> f64 {
        add_s_m(&self.tree, &self.model.points, est, gt)
    }

    /// MSSD (m), [`mssd_m`], without BOP's sphere gate.
    pub fn mssd_m(&self, est: &Rigid, gt: &Rigid) -> f64 {
        mssd_m(&self.model.points, &self.syms, est, gt)
    }

    /// MSSD (m) with bop_toolkit `eval_calc_errors.py`'s gate: `+∞` unless the two model
    /// origins are closer than the diameter (`spheres_overlap`).
    pub fn mssd_gated_m(&self, est: &Rigid, gt: &Rigid) -> f64 {
        if dist2(&est.t, &gt.t).sqrt() < self.model.diameter_m {
            self.mssd_m(est, gt)
        } else {
            f64::INFINITY
        }
    }

    /// MSPD (px) in `camera`, [`mspd_px`].
    pub fn mspd_px(&self, camera: &CameraSpec, est: &Rigid, gt: &Rigid) -> Result<f64, EvalError> {
        mspd_px(&self.model.points, &self.syms, camera, est, gt)
    }
}

/// ADD (m): bop_toolkit `pose_error.add` — the mean over model points of
/// `|R_e p + t_e − (R_g p + t_g)|` (Hinterstoisser et al., ACCV'12).
pub fn add_m(points: &[V3], est: &Rigid, gt: &Rigid) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    let s: f64 = points
        .iter()
        .map(|p| dist2(&est.apply(p), &gt.apply(p)).sqrt())
        .sum();
    s / points.len() as f64
}

/// ADD-S (m): bop_toolkit `pose_error.adi` — the mean over the model points in the
/// ground-truth pose of the distance to the nearest model point in the estimated pose.
/// `tree` is a [`KdTree`] of `points` (object frame): the query is made in the estimate's
/// object frame, `q = R_eᵀ (R_g p + t_g − t_e)`, which has the same distances, so the tree is
/// built once per model. Equals [`add_s_brute_m`] up to rounding.
pub fn add_s_m(tree: &KdTree, points: &[V3], est: &Rigid, gt: &Rigid) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    // est⁻¹ · gt, applied to each point; the search starts from the distance to the same
    // vertex (its nearest neighbour when the estimate is good), which keeps it exact.
    let rel = est.inverse().compose(gt);
    let s: f64 = points
        .iter()
        .map(|p| {
            let q = rel.apply(p);
            tree.nearest_d2_below(&q, dist2(&q, p)).sqrt()
        })
        .sum();
    s / points.len() as f64
}

/// ADD-S (m) by brute force in the world frame (O(n²); for tests and references).
pub fn add_s_brute_m(points: &[V3], est: &Rigid, gt: &Rigid) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    let pe: Vec<V3> = points.iter().map(|p| est.apply(p)).collect();
    let s: f64 = points
        .iter()
        .map(|p| brute_nearest_d2(&pe, &gt.apply(p)).sqrt())
        .sum();
    s / points.len() as f64
}

/// The ground-truth pose composed with each symmetry: `R_g S_R`, `R_g S_t + t_g`
/// (bop_toolkit `pose_error.mssd` / `mspd`).
fn gt_syms<'a>(syms: &'a [Rigid], gt: &Rigid) -> impl Iterator<Item = Rigid> + 'a {
    let gt = *gt;
    syms.iter().map(move |s| gt.compose(s))
}

/// MSSD (m): bop_toolkit `pose_error.mssd` — `min` over the symmetries `S` of `max` over the
/// model points of `|R_e p + t_e − (R_g S p + t_g')|` (BOP Challenge 2019). A symmetry is
/// abandoned as soon as its running maximum reaches the best so far (it can no longer be the
/// minimum), which changes no result.
pub fn mssd_m(points: &[V3], syms: &[Rigid], est: &Rigid, gt: &Rigid) -> f64 {
    let pe: Vec<V3> = points.iter().map(|p| est.apply(p)).collect();
    let mut best = f64::INFINITY;
    for g in gt_syms(syms, gt) {
        let mut worst = 0.0_f64;
        for (p, e) in points.iter().zip(&pe) {
            let d = dist2(e, &g.apply(p));
            if d > worst {
                worst = d;
                if worst >= best {
                    break;
                }
            }
        }
        if worst < best {
            best = worst;
        }
    }
    best.sqrt()
}

/// MSPD (px): bop_toolkit `pose_error.mspd` — `min` over the symmetries of `max` over the model
/// points of the distance between their projections (`misc.project_pts`) into `camera` under
/// the estimated and the symmetry-transformed ground-truth pose. Poses are world frame; they
/// are taken into the camera as `T_world_camera⁻¹ · T_world_object`. A non-finite projection
/// distance (a point in the camera's plane) counts as `+∞`; bop_toolkit would give NaN.
pub fn mspd_px(
    points: &[V3],
    syms: &[Rigid],
    camera: &CameraSpec,
    est: &Rigid,
    gt: &Rigid,
) -> Result<f64, EvalError> {
    let cam_inv = camera.world_from_camera()?.inverse();
    let est_c = cam_inv.compose(est);
    let gt_c = cam_inv.compose(gt);
    let pe: Vec<[f64; 2]> = points
        .iter()
        .map(|p| camera.project(&est_c.apply(p)))
        .collect();
    let mut best = f64::INFINITY;
    for g in gt_syms(syms, &gt_c) {
        let mut worst = 0.0_f64;
        for (p, e) in points.iter().zip(&pe) {
            let q = camera.project(&g.apply(p));
            let (du, dv) = (e[0] - q[0], e[1] - q[1]);
            let mut d = du * du + dv * dv;
            if !d.is_finite() {
                d = f64::INFINITY;
            }
            if d > worst {
                worst = d;
                if worst >= best {
                    break;
                }
            }
        }
        if worst < best {
            best = worst;
        }
    }
    Ok(best.sqrt())
}

/// The distance between two translations (m), for reporting.
pub fn translation_error_m(est: &Rigid, gt: &Rigid) -> f64 {
    let d = sub(&est.t, &gt.t);
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::Pose7;
    use dexrig_fit::rng::Rng;

    fn cube_points(half: f64) -> Vec<V3> {
        // The 8 corners and the 6 face centres of a cube centred on the origin.
        let mut v = Vec::new();
        for x in [-half, half] {
            for y in [-half, half] {
                for z in [-half, half] {
                    v.push([x, y, z]);
                }
            }
        }
        for k in 0..3 {
            for s in [-half, half] {
                let mut p = [0.0; 3];
                p[k] = s;
                v.push(p);
            }
        }
        v
    }

    fn rigid(p: Pose7) -> Rigid {
        Rigid::from_pose7(&p).unwrap()
    }

    fn rot_z(angle: f64, t: V3) -> Rigid {
        let h = angle / 2.0;
        rigid([0.0, 0.0, h.sin(), h.cos(), t[0], t[1], t[2]])
    }

    #[test]
    fn add_of_a_pure_translation_is_its_length() {
        let pts = cube_points(0.05);
        let gt = rot_z(0.3, [0.1, 0.2, 0.7]);
        let est = rot_z(0.3, [0.1 + 0.003, 0.2 - 0.004, 0.7]);
        assert!((add_m(&pts, &est, &gt) - 0.005).abs() < 1e-15);
        // ADD-S ≤ ADD, and both are 0 at the truth.
        let tree = KdTree::new(&pts);
        assert!(add_s_m(&tree, &pts, &est, &gt) <= add_m(&pts, &est, &gt) + 1e-15);
        assert_eq!(add_m(&pts, &gt, &gt), 0.0);
        assert!(add_s_m(&tree, &pts, &gt, &gt) < 1e-15);
    }

    #[test]
    fn add_s_of_a_cube_turned_90_degrees_is_zero_and_add_is_not() {
        let pts = cube_points(0.05);
        let tree = KdTree::new(&pts);
        let gt = rot_z(0.4, [0.0, 0.1, 0.8]);
        let est = rot_z(0.4 + std::f64::consts::FRAC_PI_2, [0.0, 0.1, 0.8]);
        assert!(add_s_m(&tree, &pts, &est, &gt) < 1e-12);
        assert!(add_m(&pts, &est, &gt) > 0.03);
    }

    #[test]
    fn add_s_tree_equals_brute_force_on_random_poses() {
        let mut rng = Rng::new(3);
        let pts: Vec<V3> = (0..600)
            .map(|_| {
                [
                    rng.range(-0.05, 0.05),
                    rng.range(-0.03, 0.03),
                    rng.range(-0.1, 0.1),
                ]
            })
            .collect();
        let tree = KdTree::new(&pts);
        for _ in 0..20 {
            let q = rng.unit_vector();
            let w = rng.range(0.1, 1.0);
            let gt = rigid([q.x, q.y, q.z, w, rng.range(-1.0, 1.0), 0.1, 0.9]);
            let q2 = rng.unit_vector();
            let est = rigid([q2.x, q2.y, q2.z, 1.0, gt.t[0] + 0.01, 0.12, 0.88]);
            let a = add_s_m(&tree, &pts, &est, &gt);
            let b = add_s_brute_m(&pts, &est, &gt);
            assert!((a - b).abs() < 1e-12, "{a} {b}");
            assert!(a <= add_m(&pts, &est, &gt) + 1e-12);
        }
    }

    #[test]
    fn mssd_takes_the_best_symmetry() {
        // A box with a 180° symmetry about z.
        let pts: Vec<V3> = cube_points(1.0)
            .iter()
            .map(|p| [p[0] * 0.1, p[1] * 0.04, p[2] * 0.02])
            .collect();
        let flip = Symmetry {
            r: [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]],
            t: [0.0; 3],
        };
        let syms_none: Vec<Rigid> = symmetries_none().iter().map(Symmetry::rigid).collect();
        let syms_flip: Vec<Rigid> = symmetries_discrete(&[flip])
            .iter()
            .map(Symmetry::rigid)
            .collect();
        assert_eq!(syms_flip.len(), 2);
        let gt = rot_z(0.2, [0.3, 0.0, 0.9]);
        let est = rot_z(0.2 + std::f64::consts::PI, [0.3, 0.0, 0.9 + 0.002]);
        // With the symmetry only the 2 mm offset remains; without it the far corner is off by
        // the box's xy diagonal (2·√(0.1² + 0.04²)), give or take the offset.
        assert!((mssd_m(&pts, &syms_flip, &est, &gt) - 0.002).abs() < 1e-12);
        let diag = 2.0 * (0.1f64 * 0.1 + 0.04 * 0.04).sqrt();
        let e = mssd_m(&pts, &syms_none, &est, &gt);
        assert!(
            (e - (diag * diag + 0.002 * 0.002).sqrt()).abs() < 1e-12,
            "{e}"
        );
    }

    #[test]
    fn mspd_of_a_shift_parallel_to_the_image_is_its_projection() {
        let cam = CameraSpec {
            serial: "c".into(),
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
            width: 640,
            height: 480,
            t_world_camera: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        };
        let pts = cube_points(0.03);
        let syms: Vec<Rigid> = symmetries_none().iter().map(Symmetry::rigid).collect();
        let gt = rot_z(0.0, [0.0, 0.0, 1.0]);
        let est = rot_z(0.0, [0.001, 0.0, 1.0]);
        // Every point at depth z moves 600·0.001/z px; the nearest points (z = 0.97) most.
        let e = mspd_px(&pts, &syms, &cam, &est, &gt).unwrap();
        assert!((e - 0.6 / 0.97).abs() < 1e-9, "{e}");
        assert_eq!(mspd_px(&pts, &syms, &cam, &gt, &gt).unwrap(), 0.0);
    }

    #[test]
    fn continuous_symmetries_are_discretised_as_bop_toolkit_does() {
        let syms = symmetries_continuous([0.0, 0.0, 2.0], [0.01, 0.02, 0.0]);
        assert_eq!(syms.len(), 315);
        assert_eq!(syms[0].r, IDENTITY);
        assert!(syms[0].t.iter().all(|v| v.abs() < 1e-18));
        let step = 2.0 * std::f64::consts::PI / 315.0;
        for (i, s) in syms.iter().enumerate() {
            // A rotation about z by i·step that fixes the axis point.
            let a = i as f64 * step;
            assert!((s.r[0][0] - a.cos()).abs() < 1e-12 && (s.r[1][0] - a.sin()).abs() < 1e-12);
            assert!((s.r[2][2] - 1.0).abs() < 1e-12);
            let fixed = Rigid { r: s.r, t: s.t }.apply(&[0.01, 0.02, 0.5]);
            assert!(dist2(&fixed, &[0.01, 0.02, 0.5]) < 1e-24);
        }
        // Discrete × continuous: 2 × 315, discrete-major, R = R_cont R_disc.
        let flip = Symmetry {
            r: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            t: [0.0, 0.0, 0.01],
        };
        let both = symmetry_transformations(
            &[flip],
            &[ContinuousSymmetry {
                axis: [0.0, 0.0, 1.0],
                offset: [0.0; 3],
            }],
            BOP_MAX_SYM_DISC_STEP,
        );
        assert_eq!(both.len(), 630);
        assert_eq!(both[315].r, flip.r);
        assert_eq!(both[315].t, flip.t);
        let r = mat_mul(&both[1].r, &flip.r);
        for (a, b) in r.iter().flatten().zip(both[316].r.iter().flatten()) {
            assert!((a - b).abs() < 1e-15);
        }
        // A coarser step gives fewer rotations: ceil(π / 0.5) = 7.
        assert_eq!(
            symmetry_transformations(
                &[],
                &[ContinuousSymmetry {
                    axis: [1.0, 0.0, 0.0],
                    offset: [0.0; 3]
                }],
                0.5
            )
            .len(),
            7
        );
    }

    #[test]
    fn diameter_is_the_largest_pairwise_distance() {
        let pts = cube_points(0.05);
        assert!((diameter_m(&pts) - 0.1 * 3f64.sqrt()).abs() < 1e-15);
        assert_eq!(diameter_m(&pts[..1]), 0.0);
    }

    #[test]
    fn prepared_model_validates() {
        let mut m = ObjectModel {
            points: cube_points(0.05),
            faces: vec![[0, 1, 2]],
            diameter_m: 0.17,
            symmetries: symmetries_none(),
        };
        assert!(PreparedModel::new(&m).is_ok());
        m.faces.push([0, 1, 99]);
        assert!(PreparedModel::new(&m).is_err());
        m.faces.pop();
        m.symmetries.clear();
        assert!(PreparedModel::new(&m).is_err());
    }

    /// The checked discretisation refuses a step that would make billions of rotations and
    /// non-rigid input at once; a prepared model refuses a non-rigid or over-long set.
    #[test]
    fn unusable_symmetries_are_refused_before_any_work() {
        let started = std::time::Instant::now();
        let c = [ContinuousSymmetry {
            axis: [0.0, 0.0, 1.0],
            offset: [0.0; 3],
        }];
        for step in [1e-300, 0.0, -1.0, f64::NAN] {
            let e = checked_symmetry_transformations(&[], &c, step).unwrap_err();
            assert!(
                e.to_string().contains("transformations") || e.to_string().contains("step"),
                "{e}"
            );
        }
        assert_eq!(
            checked_symmetry_transformations(&[], &c, BOP_MAX_SYM_DISC_STEP)
                .unwrap()
                .len(),
            315
        );
        let two = Symmetry {
            r: [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]],
            t: [0.0; 3],
        };
        let e = checked_symmetry_transformations(&[two], &[], BOP_MAX_SYM_DISC_STEP)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("symmetries_discrete[0]") && e.contains("rigid"),
            "{e}"
        );
        assert!(started.elapsed() < std::time::Duration::from_secs(2));
        let model = |symmetries: Vec<Symmetry>| ObjectModel {
            points: vec![[0.0; 3], [0.1, 0.0, 0.0]],
            faces: vec![],
            diameter_m: 0.1,
            symmetries,
        };
        let m = model(vec![Symmetry::IDENTITY, two]);
        let e = PreparedModel::new(&m).unwrap_err().to_string();
        assert!(e.contains("symmetry 1") && e.contains("rigid"), "{e}");
        let m = model(vec![Symmetry::IDENTITY; MAX_SYMMETRY_TRANSFORMATIONS + 1]);
        let e = PreparedModel::new(&m).unwrap_err().to_string();
        assert!(e.contains("MAX_SYMMETRY_TRANSFORMATIONS"), "{e}");
        assert!(
            PreparedModel::new(&model(symmetries_continuous([0.0, 0.0, 1.0], [0.0; 3]))).is_ok()
        );
    }
}
