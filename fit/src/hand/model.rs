//! The hand model: data, shape, pose, forward kinematics, skinning and the pose Jacobian.

use nalgebra::{Matrix3, Rotation3};

use crate::math::{hat, Vec3};

/// MANO joints: 0 wrist; 1–3 index; 4–6 middle; 7–9 pinky; 10–12 ring; 13–15 thumb.
pub const NUM_JOINTS: usize = 16;
/// 16 joints + 5 fingertips.
pub const NUM_KEYPOINTS: usize = 21;
/// DexYCB `pose_m`: 3 global axis-angle, 45 joint (axis-angle or PCA), 3 translation (m).
pub const NUM_POSE_PARAMS: usize = 51;

/// Parent of each MANO joint (`usize::MAX` for the root).
const PARENTS: [usize; NUM_JOINTS] = [usize::MAX, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14];

/// Parent of MANO joint `j` (`None` for the wrist or out of range).
pub fn joint_parent(j: usize) -> Option<usize> {
    PARENTS.get(j).copied().filter(|p| *p != usize::MAX)
}

/// DexYCB's 21-keypoint order over (16 MANO joints, then tips thumb, index, middle, ring,
/// pinky as 16–20): wrist, thumb mcp/pip/dip/tip, index …, little.
pub const DEXYCB_KEYPOINTS: [usize; NUM_KEYPOINTS] = [
    0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20,
];

/// The MANO joint that ends in each fingertip (thumb, index, middle, ring, pinky).
pub const TIP_JOINTS: [usize; 5] = [15, 3, 6, 12, 9];

/// The identity PCA basis (45 × 45, row-major): PCA coefficients are the joint axis-angles,
/// for models without MANO's PCA space.
pub fn identity_pca() -> Vec<f64> {
    let mut c = vec![0.0; 45 * 45];
    for i in 0..45 {
        c[i * 45 + i] = 1.0;
    }
    c
}

/// The 15 joint rotations of a hand closed by `s` (0 open, 1 a power grasp around a can):
/// every finger joint flexed about +y (MCP 0.9 s, PIP 1.2 s, DIP 0.8 s rad), the thumb turned
/// across the palm. A left hand is the mirror image in its y, so the thumb's axis-angles negate
/// their x and z.
pub fn closed_joints(side: Side, s: f64) -> [Vec3; 15] {
    let m = if side == Side::Left { -1.0 } else { 1.0 };
    let mut j = [Vec3::zeros(); 15];
    for f in 0..4 {
        j[3 * f] = Vec3::new(0.0, 0.9 * s, 0.0);
        j[3 * f + 1] = Vec3::new(0.0, 1.2 * s, 0.0);
        j[3 * f + 2] = Vec3::new(0.0, 0.8 * s, 0.0);
    }
    j[12] = Vec3::new(0.3 * s * m, 0.2 * s, -0.4 * s * m);
    j[13] = Vec3::new(0.0, 0.5 * s, 0.0);
    j[14] = Vec3::new(0.0, 0.6 * s, 0.0);
    j
}

/// Which hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Right hand.
    Right,
    /// Left hand.
    Left,
}

/// Up to 4 skinning influences of one vertex; unused slots have weight 0. Weights sum to 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkinWeights {
    /// Joint indices.
    pub joints: [u8; 4],
    /// Weights.
    pub weights: [f64; 4],
}

/// Per-joint, per-axis-angle-component limits (rad) for joints 1–15, as soft barriers.
pub type JointLimits = [[(f64, f64); 3]; 15];

/// Which finger each MANO joint belongs to, in [`HandShape::fingers`] order (thumb, index,
/// middle, ring, pinky); the wrist's entry is unused.
pub const FINGER_OF_JOINT: [usize; NUM_JOINTS] = [0, 1, 1, 1, 2, 2, 2, 4, 4, 4, 3, 3, 3, 0, 0, 0];

/// A subject's hand shape, estimated once per subject and then frozen: for models without
/// shape blend shapes (the default hand, glTF hands) a global scale, a palm length, a girth and
/// per-finger bone-length scales; for MANO files the 10 β. Both apply to any model (β are ignored without blend
/// shapes).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct HandShape {
    /// Global scale about the wrist joint (1: the model's size).
    pub scale: f64,
    /// Palm length (wrist to the MCPs, along the wrist → middle MCP direction), on top of
    /// `scale`; across the palm only `scale` applies.
    #[serde(default = "one")]
    pub palm: f64,
    /// Girth: the surface's distance from the bones, across them (palm thickness and width,
    /// finger thickness), on top of `scale`; joints do not move with it.
    #[serde(default = "one")]
    pub girth: f64,
    /// Bone-length scales within each finger (thumb, index, middle, ring, pinky), on top of
    /// `scale`.
    pub fingers: [f64; 5],
    /// MANO shape coefficients.
    pub betas: [f64; 10],
}

fn one() -> f64 {
    1.0
}

impl Default for HandShape {
    fn default() -> Self {
        Self {
            scale: 1.0,
            palm: 1.0,
            girth: 1.0,
            fingers: [1.0; 5],
            betas: [0.0; 10],
        }
    }
}

impl HandShape {
    /// The model's own size with shape coefficients `betas`.
    pub fn from_betas(betas: &[f64; 10]) -> Self {
        Self {
            betas: *betas,
            ..Self::default()
        }
    }

    /// No bone scaling (scale and every finger exactly 1).
    pub fn is_unscaled(&self) -> bool {
        self.scale == 1.0
            && self.palm == 1.0
            && self.girth == 1.0
            && self.fingers.iter().all(|f| *f == 1.0)
    }

    /// Every value finite.
    pub fn is_finite(&self) -> bool {
        self.scale.is_finite()
            && self.palm.is_finite()
            && self.girth.is_finite()
            && self.fingers.iter().all(|f| f.is_finite())
            && self.betas.iter().all(|b| b.is_finite())
    }
}

/// A hand model in its hand frame (metres).
#[derive(Debug, Clone)]
pub struct HandModel {
    /// Which hand.
    pub side: Side,
    /// Rest-shape vertices (m), before shape blend shapes.
    pub v_template: Vec<Vec3>,
    /// Triangles, counter-clockwise from outside.
    pub faces: Vec<[u32; 3]>,
    /// Skinning weights per vertex.
    pub weights: Vec<SkinWeights>,
    /// Rest joint positions (m) for the template shape.
    pub joints_template: [Vec3; NUM_JOINTS],
    /// Sparse joint regressor (per joint: (vertex, weight)), to recompute joints after shape
    /// blend shapes. `None`: joints move with nothing (shape blend shapes absent).
    pub j_regressor: Option<Vec<Vec<(u32, f64)>>>,
    /// Shape blend shapes, per vertex a 3×10 matrix (m per unit beta), row-major.
    pub shapedirs: Option<Vec<[f64; 30]>>,
    /// Pose blend shapes, per vertex 3×135 (m per unit of vec(R_k − I), k = 1..15), row-major.
    pub posedirs: Option<Vec<f64>>,
    /// PCA basis (45 × 45, row-major; row c is component c) for the joint rotations.
    pub hands_components: Vec<f64>,
    /// PCA mean (45).
    pub hands_mean: [f64; 45],
    /// Fingertip vertex indices: thumb, index, middle, ring, pinky.
    pub tips: [u32; 5],
    /// Fingertip keypoints carried rigidly by each finger's last joint instead of the tip
    /// vertices: the rest offset (m, hand frame) from that joint (15, 3, 6, 12, 9) to the tip.
    /// A skeleton file's own tip joints (glTF); `None`: the keypoints are the tip vertices.
    pub tip_offsets: Option<[Vec3; 5]>,
    /// Per-DoF joint limits.
    pub limits: JointLimits,
    /// Faces that data points must not associate with (the open wrist end, where the forearm
    /// continues): a point whose closest hand triangle is one of these is ignored.
    pub no_association: Vec<bool>,
}

/// A hand with its subject's shape applied (computed once per subject).
#[derive(Debug, Clone)]
pub struct ShapedHand {
    /// Shaped rest vertices (m, hand frame).
    pub vertices: Vec<Vec3>,
    /// Shaped rest joints (m, hand frame).
    pub joints: [Vec3; NUM_JOINTS],
    /// The model's fingertip offsets ([`HandModel::tip_offsets`]) with the shape's bone scales
    /// applied (m, hand frame); `None` when the model's tips are vertices.
    pub tip_offsets: Option<[Vec3; 5]>,
}

/// A hand pose: global axis-angle about the rest root joint, 15 joint axis-angles (each in its
/// parent's frame), translation (m, world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandPose {
    /// Global rotation (axis-angle, rad).
    pub global: Vec3,
    /// Joint rotations 1–15 (axis-angle, rad).
    pub joints: [Vec3; 15],
    /// Translation (m).
    pub trans: Vec3,
}

impl Default for HandPose {
    fn default() -> Self {
        Self {
            global: Vec3::zeros(),
            joints: [Vec3::zeros(); 15],
            trans: Vec3::zeros(),
        }
    }
}

impl HandPose {
    /// The 51 parameters in axis-angle form: global (3), joints (45), translation (3).
    pub fn to_params(&self) -> [f64; NUM_POSE_PARAMS] {
        let mut p = [0.0; NUM_POSE_PARAMS];
        p[..3].copy_from_slice(self.global.as_slice());
        for (j, r) in self.joints.iter().enumerate() {
            p[3 + 3 * j..6 + 3 * j].copy_from_slice(r.as_slice());
        }
        p[48..].copy_from_slice(self.trans.as_slice());
        p
    }

    /// From 51 axis-angle parameters.
    pub fn from_params(p: &[f64; NUM_POSE_PARAMS]) -> Self {
        let v = |i: usize| Vec3::new(p[i], p[i + 1], p[i + 2]);
        let mut joints = [Vec3::zeros(); 15];
        for (j, r) in joints.iter_mut().enumerate() {
            *r = v(3 + 3 * j);
        }
        Self {
            global: v(0),
            joints,
            trans: v(48),
        }
    }

    /// From DexYCB `pose_m` (51 values): `[0:3]` global, `[3:48]` 45 PCA coefficients with
    /// `θ = hands_mean + c · hands_components`, `[48:51]` translation (m).
    pub fn from_pose_m(model: &HandModel, pose_m: &[f64; NUM_POSE_PARAMS]) -> Self {
        let mut theta = model.hands_mean;
        for (c, coef) in pose_m[3..48].iter().enumerate() {
            for (t, out) in theta.iter_mut().enumerate() {
                *out += coef
                    * model
                        .hands_components
                        .get(c * 45 + t)
                        .copied()
                        .unwrap_or(0.0);
            }
        }
        let mut p = *pose_m;
        p[3..48].copy_from_slice(&theta);
        Self::from_params(&p)
    }
}

/// The left Jacobian of SO(3) at rotation vector `w`: `R(w + δ) ≈ exp([Jl(w) δ]×) R(w)`.
pub fn left_jacobian(w: &Vec3) -> Matrix3<f64> {
    let t = w.norm();
    let k = hat(w);
    if t < 1e-6 {
        Matrix3::identity() + k * 0.5 + k * k / 6.0
    } else {
        Matrix3::identity()
            + k * ((1.0 - t.cos()) / (t * t))
            + k * k * ((t - t.sin()) / (t * t * t))
    }
}

fn rot(w: &Vec3) -> Matrix3<f64> {
    *Rotation3::new(*w).matrix()
}

/// A posed hand: world vertices, joints and what the Jacobian needs.
#[derive(Debug, Clone, Default)]
pub struct Posed {
    /// World vertices (m).
    pub vertices: Vec<Vec3>,
    /// World joint positions (m).
    pub joints: Vec<Vec3>,
    /// World rotation of each joint's frame.
    pub rotations: Vec<Matrix3<f64>>,
    /// Fingertip offsets of the shaped hand (copied from [`ShapedHand::tip_offsets`]).
    pub tip_offsets: Option<[Vec3; 5]>,
    /// For each joint k and axis a: the world rotation axis `ω_{k,a}` a unit change of
    /// parameter (k, a) turns the subtree of k about `joints[k]` (k = 0: global).
    pub axes: Vec<[Vec3; 3]>,
    /// Per vertex and influence: `A_j v̄` (the vertex as joint j alone would place it).
    pub partial: Vec<[Vec3; 4]>,
}

impl Posed {
    /// The 21 keypoints in DexYCB order (m, world).
    pub fn keypoints(&self, model: &HandModel) -> [Vec3; NUM_KEYPOINTS] {
        let mut all = [Vec3::zeros(); NUM_KEYPOINTS];
        for j in 0..NUM_JOINTS {
            all[j] = self.joints.get(j).copied().unwrap_or_else(Vec3::zeros);
        }
        for (t, &v) in model.tips.iter().enumerate() {
            all[16 + t] = match self.tip_offsets.as_ref().or(model.tip_offsets.as_ref()) {
                Some(off) => {
                    let k = TIP_JOINTS[t];
                    match (self.joints.get(k), self.rotations.get(k)) {
                        (Some(p), Some(r)) => p + r * off[t],
                        _ => Vec3::zeros(),
                    }
                }
                None => self
                    .vertices
                    .get(v as usize)
                    .copied()
                    .unwrap_or_else(Vec3::zeros),
            };
        }
        DEXYCB_KEYPOINTS.map(|i| all[i])
    }
}

impl HandModel {
    /// The same hand uniformly scaled by `s` about the wrist's hand-frame origin (a subject's
    /// hand size): vertices, joints, tip offsets and blend shapes; limits are unchanged.
    pub fn scaled(&self, s: f64) -> HandModel {
        let mut m = self.clone();
        for v in &mut m.v_template {
            *v *= s;
        }
        for j in &mut m.joints_template {
            *j *= s;
        }
        if let Some(off) = &mut m.tip_offsets {
            for o in off.iter_mut() {
                *o *= s;
            }
        }
        if let Some(sd) = &mut m.shapedirs {
            for row in sd.iter_mut() {
                for x in row.iter_mut() {
                    *x *= s;
                }
            }
        }
        if let Some(pd) = &mut m.posedirs {
            for x in pd.iter_mut() {
                *x *= s;
            }
        }
        m
    }

    /// Applies shape blend shapes for `betas` (and re-regresses the joints when a regressor is
    /// present). Betas are ignored when the model has no shape blend shapes.
    pub fn shaped(&self, betas: &[f64; 10]) -> ShapedHand {
        self.shaped_by(&HandShape::from_betas(betas))
    }

    /// Applies a subject's [`HandShape`]: shape blend shapes for its betas (re-regressing the
    /// joints when a regressor is present), then its bone scales about the wrist joint.
    ///
    /// Bone scales: every rest bone `j_k − j_parent` is scaled by `scale`, and the bones within
    /// a finger (parent not the wrist) also by that finger's scale, so the palm keeps its
    /// proportions and the MCPs stay on it. A vertex follows its skinning joints: `v' = Σ_j w_j
    /// (j'_j + s (f_j a_j a_jᵀ u_j + γ (u_j − a_j a_jᵀ u_j)))` with `u_j = v − j_j`, `a_j` the
    /// direction of the segment joint `j` moves, `f_j` its length scale (palm or finger) and
    /// `γ` the girth: segments lengthen by their scale and thicken by the girth.
    pub fn shaped_by(&self, shape: &HandShape) -> ShapedHand {
        let betas = &shape.betas;
        let mut vertices = self.v_template.clone();
        if let Some(sd) = &self.shapedirs {
            for (v, s) in vertices.iter_mut().zip(sd) {
                for r in 0..3 {
                    v[r] += (0..10).map(|b| s[r * 10 + b] * betas[b]).sum::<f64>();
                }
            }
        }
        let joints = match (&self.j_regressor, &self.shapedirs) {
            (Some(reg), Some(_)) => {
                let mut j = [Vec3::zeros(); NUM_JOINTS];
                for (row, out) in reg.iter().zip(j.iter_mut()) {
                    *out = row
                        .iter()
                        .map(|(v, w)| {
                            vertices
                                .get(*v as usize)
                                .copied()
                                .unwrap_or_else(Vec3::zeros)
                                * *w
                        })
                        .sum();
                }
                j
            }
            _ => self.joints_template,
        };
        let tip_offsets = self.tip_offsets.map(|off| {
            let mut o = off;
            for (t, x) in o.iter_mut().enumerate() {
                *x *= shape.scale * shape.fingers[t];
            }
            o
        });
        if shape.is_unscaled() {
            return ShapedHand {
                vertices,
                joints,
                tip_offsets,
            };
        }
        // Per joint: the length scale of the segment it moves, and that segment's direction
        // (to its child; the last joint of a finger continues its parent's bone).
        let mut g = [1.0; NUM_JOINTS];
        let mut axis = [Vec3::zeros(); NUM_JOINTS];
        let mut scaled = joints;
        // The palm: lengthwise along the wrist → middle MCP direction by `palm`.
        g[0] = shape.palm;
        axis[0] = (joints[4] - joints[0])
            .try_normalize(1e-12)
            .unwrap_or_else(Vec3::zeros);
        for k in 1..NUM_JOINTS {
            let p = PARENTS[k];
            g[k] = shape.fingers[FINGER_OF_JOINT[k]];
            let d = joints[k] - joints[p];
            scaled[k] = scaled[p]
                + if p == 0 {
                    (d + axis[0] * axis[0].dot(&d) * (shape.palm - 1.0)) * shape.scale
                } else {
                    d * (g[k] * shape.scale)
                };
            let child = (k + 1..NUM_JOINTS).find(|c| PARENTS[*c] == k);
            let dir = match child {
                Some(c) => joints[c] - joints[k],
                None => joints[k] - joints[p],
            };
            axis[k] = dir.try_normalize(1e-12).unwrap_or_else(Vec3::zeros);
        }
        for (i, v) in vertices.iter_mut().enumerate() {
            let sw = self.weights.get(i).copied().unwrap_or(SkinWeights {
                joints: [0; 4],
                weights: [1.0, 0.0, 0.0, 0.0],
            });
            let mut out = Vec3::zeros();
            let mut total = 0.0;
            for s in 0..4 {
                let j = sw.joints[s] as usize;
                if sw.weights[s] == 0.0 || j >= NUM_JOINTS {
                    continue;
                }
                // Lengthwise by the segment's scale, across by the girth (both × the scale).
                let u = *v - joints[j];
                let along = axis[j] * axis[j].dot(&u);
                out += (scaled[j] + ((u - along) * shape.girth + along * g[j]) * shape.scale)
                    * sw.weights[s];
                total += sw.weights[s];
            }
            if total > 0.0 {
                *v = out / total;
            }
        }
        ShapedHand {
            vertices,
            joints: scaled,
            tip_offsets,
        }
    }

    /// Forward kinematics and skinning into `out` (buffers reused).
    ///
    /// World joint positions: `p_0 = j0 + t`, `p_k = p_parent + W_parent (j_k − j_parent)`,
    /// with world rotations `W_0 = R(global)`, `W_k = W_parent R(θ_k)`. Vertices:
    /// `v = Σ_j w_j (W_j (v̄ − j_j) + p_j)`, with `v̄` the shaped rest vertex plus pose blend
    /// shapes when the model has them.
    pub fn pose_into(&self, shaped: &ShapedHand, pose: &HandPose, out: &mut Posed) {
        let mut local = [Matrix3::identity(); NUM_JOINTS];
        local[0] = rot(&pose.global);
        for k in 1..NUM_JOINTS {
            local[k] = rot(&pose.joints[k - 1]);
        }
        out.rotations.resize(NUM_JOINTS, Matrix3::identity());
        out.joints.resize(NUM_JOINTS, Vec3::zeros());
        out.axes.resize(NUM_JOINTS, [Vec3::zeros(); 3]);
        for k in 0..NUM_JOINTS {
            let theta = if k == 0 {
                pose.global
            } else {
                pose.joints[k - 1]
            };
            let jl = left_jacobian(&theta);
            match joint_parent(k) {
                None => {
                    out.rotations[0] = local[0];
                    out.joints[0] = shaped.joints[0] + pose.trans;
                    out.axes[0] = [
                        jl.column(0).into(),
                        jl.column(1).into(),
                        jl.column(2).into(),
                    ];
                }
                Some(p) => {
                    let wp = out.rotations[p];
                    out.rotations[k] = wp * local[k];
                    out.joints[k] = out.joints[p] + wp * (shaped.joints[k] - shaped.joints[p]);
                    let m = wp * jl;
                    out.axes[k] = [m.column(0).into(), m.column(1).into(), m.column(2).into()];
                }
            }
        }
        out.tip_offsets = shaped.tip_offsets;
        let n = shaped.vertices.len();
        out.vertices.resize(n, Vec3::zeros());
        out.partial.resize(n, [Vec3::zeros(); 4]);
        let pose_feature: Option<Vec<f64>> = self.posedirs.as_ref().map(|_| {
            let mut f = Vec::with_capacity(135);
            for r in local.iter().skip(1) {
                let d = r - Matrix3::identity();
                for i in 0..3 {
                    for j in 0..3 {
                        f.push(d[(i, j)]);
                    }
                }
            }
            f
        });
        for i in 0..n {
            let mut vbar = shaped.vertices[i];
            if let (Some(pd), Some(f)) = (&self.posedirs, &pose_feature) {
                for r in 0..3 {
                    let row = (i * 3 + r) * 135;
                    if let Some(slice) = pd.get(row..row + 135) {
                        vbar[r] += slice.iter().zip(f).map(|(a, b)| a * b).sum::<f64>();
                    }
                }
            }
            let sw = self.weights.get(i).copied().unwrap_or(SkinWeights {
                joints: [0; 4],
                weights: [1.0, 0.0, 0.0, 0.0],
            });
            let mut v = Vec3::zeros();
            for s in 0..4 {
                let j = sw.joints[s] as usize;
                if sw.weights[s] == 0.0 || j >= NUM_JOINTS {
                    out.partial[i][s] = Vec3::zeros();
                    continue;
                }
                let y = out.rotations[j] * (vbar - shaped.joints[j]) + out.joints[j];
                out.partial[i][s] = y;
                v += y * sw.weights[s];
            }
            out.vertices[i] = v;
        }
    }

    /// Convenience: a freshly allocated [`Posed`].
    pub fn pose(&self, shaped: &ShapedHand, pose: &HandPose) -> Posed {
        let mut out = Posed::default();
        self.pose_into(shaped, pose, &mut out);
        out
    }

    /// `∂x/∂P` for a point `x = Σ_c bary_c v_c` on triangle `tri` of the posed hand, as a
    /// 3 × 51 matrix (columns in the [`HandPose::to_params`] order), accumulated into `out`
    /// scaled by `scale`, projected on `n`: `out[p] += scale · n · ∂x/∂P_p`.
    ///
    /// Exact for linear blend skinning. Pose blend shapes (MANO files) are left out of the
    /// Jacobian (a Gauss–Newton approximation); they are in the forward pass.
    pub fn accumulate_point_jacobian(
        &self,
        posed: &Posed,
        tri: u32,
        bary: &[f64; 3],
        n: &Vec3,
        scale: f64,
        out: &mut [f64; NUM_POSE_PARAMS],
    ) {
        let Some(f) = self.faces.get(tri as usize) else {
            return;
        };
        self.accumulate_jacobian(
            posed,
            &[(f[0], bary[0]), (f[1], bary[1]), (f[2], bary[2])],
            n,
            scale,
            out,
        );
    }

    /// `∂q/∂P` for a world point `q` (m) rigidly attached to bone (MANO joint) `bone`, projected
    /// on `n` and accumulated into `out` scaled by `scale`: `out[p] += scale · n · ∂q/∂P_p`.
    /// A unit change of parameter (k, a) of every joint k on the chain from `bone` to the root
    /// turns `q` about `posed.joints[k]` by the world axis `posed.axes[k][a]`, so
    /// `∂q/∂P_(k,a) = ω_(k,a) × (q − p_k)`; the translation moves it one for one. This is the
    /// Jacobian of a point on a bone's rigid surface (the bone grids, [`crate::bone_grid`]),
    /// not of a skinned point.
    pub fn accumulate_rigid_point_jacobian(
        &self,
        posed: &Posed,
        bone: usize,
        q: &Vec3,
        n: &Vec3,
        scale: f64,
        out: &mut [f64; NUM_POSE_PARAMS],
    ) {
        let mut k = bone;
        while k < NUM_JOINTS {
            let (Some(pk), Some(axes)) = (posed.joints.get(k), posed.axes.get(k)) else {
                break;
            };
            // n · (ω × s) = ω · (s × n)
            let sxn = (q - pk).cross(n);
            for a in 0..3 {
                out[3 * k + a] += scale * axes[a].dot(&sxn);
            }
            match joint_parent(k) {
                Some(p) => k = p,
                None => break,
            }
        }
        for a in 0..3 {
            out[48 + a] += scale * n[a];
        }
    }

    /// The same Jacobian as [`HandModel::accumulate_rigid_point_jacobian`] in twist form, for
    /// summing many points of one bone at once: `n · ∂q/∂P_p = r_p · [n; q × n]` (q, n world)
    /// for each returned `(p, r_p)`, every other parameter's entry being 0. With `ω = ω_(k,a)`
    /// for joint k on the chain from `bone` to the root, `r_(k,a) = [−ω × p_k; ω]`; the
    /// translation's `r = [e_a; 0]`. Writes at most 15 rows (a chain has at most 4 joints) and
    /// returns how many.
    pub fn rigid_twist_rows(
        &self,
        posed: &Posed,
        bone: usize,
        out: &mut [(usize, [f64; 6]); 15],
    ) -> usize {
        let mut m = 0;
        let mut k = bone;
        while k < NUM_JOINTS && m + 6 <= out.len() {
            let (Some(pk), Some(axes)) = (posed.joints.get(k), posed.axes.get(k)) else {
                break;
            };
            for a in 0..3 {
                let w = axes[a];
                let c = -w.cross(pk);
                out[m] = (3 * k + a, [c.x, c.y, c.z, w.x, w.y, w.z]);
                m += 1;
            }
            match joint_parent(k) {
                Some(p) => k = p,
                None => break,
            }
        }
        for a in 0..3 {
            let mut r = [0.0; 6];
            r[a] = 1.0;
            out[m] = (48 + a, r);
            m += 1;
        }
        // Ascending parameter order (the chain was walked leaf to root).
        out[..m].sort_unstable_by_key(|r| r.0);
        m
    }

    /// Like [`HandModel::accumulate_point_jacobian`] for `x = Σ w_c v_c` over any vertices
    /// (weights summing to 1), e.g. a single vertex with weight 1.
    pub fn accumulate_jacobian(
        &self,
        posed: &Posed,
        verts: &[(u32, f64)],
        n: &Vec3,
        scale: f64,
        out: &mut [f64; NUM_POSE_PARAMS],
    ) {
        // s_k = Σ_c Σ_{j ∈ subtree(k)} bary_c w_cj (y_cj − p_k), accumulated per joint k.
        let mut s = [Vec3::zeros(); NUM_JOINTS];
        let mut used = [false; NUM_JOINTS];
        let mut total = 0.0;
        for &(vi, b) in verts {
            total += b;
            let (Some(sw), Some(part)) = (
                self.weights.get(vi as usize),
                posed.partial.get(vi as usize),
            ) else {
                continue;
            };
            for slot in 0..4 {
                let w = sw.weights[slot] * b;
                if w == 0.0 {
                    continue;
                }
                let mut k = sw.joints[slot] as usize;
                let y = part[slot];
                loop {
                    if k >= NUM_JOINTS {
                        break;
                    }
                    s[k] += (y - posed.joints[k]) * w;
                    used[k] = true;
                    match joint_parent(k) {
                        Some(p) => k = p,
                        None => break,
                    }
                }
            }
        }
        for k in 0..NUM_JOINTS {
            if !used[k] {
                continue;
            }
            // n · (ω × s) = ω · (s × n)
            let sxn = s[k].cross(n);
            let base = 3 * k; // joint 0 → params 0..3 (global), joint k → 3k..3k+3
            for a in 0..3 {
                out[base + a] += scale * posed.axes[k][a].dot(&sxn);
            }
        }
        for a in 0..3 {
            out[48 + a] += scale * total * n[a];
        }
    }
}
