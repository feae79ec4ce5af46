//! Hand acquisition from depth alone: no starting pose, no truth.
//!
//! What it does, on one fused cloud (world frame, m):
//! 1. **Unexplained points:** those above the table that no tracked object explains (the
//!    caller's `explained` test), grouped into 2 cm-voxel clusters ([`crate::cloud`]-style,
//!    26-connected, deterministic order). The largest cluster that touches the workspace
//!    boundary is the arm entering the workspace; it ends in the hand.
//! 2. **The hand end:** the cluster's principal axis (PCA) gives the arm's direction; the
//!    hand is at the end farther from the boundary. The wrist is sought a hand length
//!    (`hand_length_m`) back from that end along the axis, at a few offsets.
//! 3. **Hypotheses:** wrist position × 8 rotations of the palm about the arm axis × 3
//!    canonical poses (open, relaxed, power grasp); the fingers point along the axis towards
//!    the end.
//! 4. **Fit and choose:** each hypothesis's global pose is fitted with the fingers held (40 mm
//!    gate) on the points within a hand length of the end, and scored by the share of those
//!    points it leaves unexplained, its RMS, and the share of its own surface that no measured
//!    point supports (model to data: a hand rolled palm-for-back puts its thumb where the
//!    cameras measured nothing, though it may explain every point as well as the right one;
//!    points of tracked objects count as support, since they hide the hand's contact side);
//!    the first stage runs on at most 600 of the points. The best four are then fitted
//!    whole, coarse-to-fine (40, 20 and 10 mm gates), and the best of those wins if enough of
//!    the points near the end lie on it ([`AcquireOptions::min_inlier_share`]).
//! 5. **Follow and check** (the daemon's use): a found pose is some sets old when it lands, so
//!    [`refine_hand`] first follows the hand to the newer cloud; and a new track is checked
//!    against fresh searches on later clouds ([`check_hand`]): a track started palm-for-back
//!    explains its points well enough that no loss test fires, but a later view usually lets
//!    the search score the right hand better.
//!
//! Ideas taken from depth-only trackers: a set of hypotheses each refined by local
//! optimisation and the best kept by its energy (Oikonomidis et al. 2011 score particles,
//! Qian et al. 2014 refine them by ICP-like steps); the forearm fixing the root (Tagliasacchi
//! et al. 2015's wrist band); a model-to-data term in the score (Tagliasacchi et al. 2015's
//! E_m2d, here as point support rather than a silhouette distance transform);
//! re-initialisation whenever the track is lost; the tracked pose competing with fresh
//! hypotheses (Sharp et al. 2015 re-initialise from a pool that includes the last pose). Not
//! taken (yet): fingertip detection and PSO
//! across frames.

use crate::hand::{HandPose, Side};
use crate::joint::{solve_joint_coarse_to_fine, HandState, JointOptions};
use crate::math::{Pose, Vec3};

/// Where a search may be held back: [`Pace::checkpoint`] is called before each candidate pose
/// is fitted (and before each follow step of [`refine_hand`]), so a caller running the search
/// beside a real-time loop can pause it there while the loop works, and count the candidates
/// the search fitted. The fitting core knows no clock: what a checkpoint does is the caller's.
pub trait Pace {
    /// Called before each candidate fit; may block.
    fn checkpoint(&self);
}

/// Runs the search straight through.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoPace;

impl Pace for NoPace {
    fn checkpoint(&self) {}
}

/// Translation steps of [`refine_hand`]'s follow stage.
const FOLLOW_STEPS: usize = 10;
/// Residuals over this are left out of a follow step (m).
const FOLLOW_GATE_M: f64 = 0.08;

/// Acquisition settings.
#[derive(Debug, Clone, Copy)]
pub struct AcquireOptions {
    /// Workspace crop, table frame (m): points this close to its side faces touch the boundary.
    pub workspace_min: Vec3,
    /// Workspace crop, table frame (m).
    pub workspace_max: Vec3,
    /// Distance to a side face of the crop that counts as touching the boundary (m).
    pub boundary_m: f64,
    /// The smallest cluster considered (points).
    pub min_points: usize,
    /// Wrist to the end of the extended fingers (m): the model's own length.
    pub hand_length_m: f64,
    /// Share of the points near the end that must lie within 1 cm of the fitted hand.
    pub min_inlier_share: f64,
    /// LM passes per stage.
    pub iterations: usize,
    /// Weight of the model-to-data term in a hypothesis's score: the share of the fitted
    /// hand's surface with no measured point within [`AcquireOptions::support_m`]. 0 scores by
    /// the data-to-model terms alone.
    pub support_weight: f64,
    /// Radius within which a measured point supports a point of the model's surface (m).
    pub support_m: f64,
    /// [`acquire_sized`] stops at the first size whose score is this low or lower (speed
    /// only: a poorer score tries the other sizes and the best wins). In the sim a right hand
    /// of about the model's size scores 0.20–0.28, one at the wrong size 0.35–0.52.
    pub good_score: f64,
}

impl Default for AcquireOptions {
    fn default() -> Self {
        Self {
            workspace_min: Vec3::new(-0.35, -0.35, 0.005),
            workspace_max: Vec3::new(0.35, 0.35, 0.5),
            boundary_m: 0.04,
            min_points: 150,
            hand_length_m: 0.19,
            min_inlier_share: 0.6,
            iterations: 8,
            support_weight: 1.0,
            support_m: 0.012,
            good_score: 0.3,
        }
    }
}

/// An acquired hand.
#[derive(Debug, Clone, Copy)]
pub struct Acquired {
    /// The fitted pose.
    pub pose: HandPose,
    /// Share of the points near the hand end within 1 cm of the fitted hand.
    pub inlier_share: f64,
    /// RMS distance of the fitted hand's inliers (m).
    pub rms_m: f64,
    /// Hypotheses fitted.
    pub hypotheses: usize,
    /// The search's score of the pose (lower is better): the share of the points near the
    /// hand end it leaves unexplained, plus 10 × its RMS (m), plus the share of its surface
    /// no measured point supports. 0 from [`refine_hand`], which does not score.
    pub score: f64,
}

/// A tracked hand checked against a fresh search on the same cloud ([`check_hand`]).
#[derive(Debug, Clone, Copy)]
pub struct Checked {
    /// The search's best pose, fitted and scored.
    pub found: Acquired,
    /// The tracked pose, fitted the same way on the same points, and its score.
    pub tracked: HandPose,
    /// Its score, comparable with `found.score` (lower is better).
    pub tracked_score: f64,
    /// Mean distance between the two poses' 21 keypoints (m): near 0 when the search found
    /// the tracked hand again.
    pub keypoint_gap_m: f64,
}

/// Why no hand was acquired.
#[derive(Debug, Clone, PartialEq)]
pub enum NotAcquired {
    /// No unexplained cluster large enough that touches the workspace boundary.
    NoArm,
    /// The best hypothesis did not explain enough points (its inlier share).
    PoorFit(f64),
}

/// Measured points hashed into cubic cells of the support radius, for "is there a point within
/// r" lookups (27 cells each). Lookups only: no iteration over the map, so nothing depends on
/// its order.
struct Support {
    cell: f64,
    cells: std::collections::HashMap<(i64, i64, i64), Vec<Vec3>>,
}

impl Support {
    fn new(points: impl Iterator<Item = Vec3>, radius: f64) -> Self {
        let cell = radius.max(1e-4);
        let mut cells: std::collections::HashMap<(i64, i64, i64), Vec<Vec3>> =
            std::collections::HashMap::new();
        for p in points {
            cells.entry(Self::key(&p, cell)).or_default().push(p);
        }
        Self { cell, cells }
    }

    fn key(p: &Vec3, cell: f64) -> (i64, i64, i64) {
        (
            (p.x / cell).floor() as i64,
            (p.y / cell).floor() as i64,
            (p.z / cell).floor() as i64,
        )
    }

    fn supported(&self, p: &Vec3) -> bool {
        let (x, y, z) = Self::key(p, self.cell);
        let r2 = self.cell * self.cell;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(c) = self.cells.get(&(x + dx, y + dy, z + dz)) {
                        if c.iter().any(|q| (q - p).norm_squared() <= r2) {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }

    /// Share of every `step`-th vertex with no point within the radius.
    fn unsupported_share(&self, vertices: &[Vec3], step: usize) -> f64 {
        let mut n = 0usize;
        let mut bare = 0usize;
        for v in vertices.iter().step_by(step.max(1)) {
            n += 1;
            if !self.supported(v) {
                bare += 1;
            }
        }
        if n == 0 {
            0.0
        } else {
            bare as f64 / n as f64
        }
    }
}

/// The `explained` mask of [`acquire_hand`] and [`refine_hand`]: per point of `points`
/// (world, m), whether it lies within `margin_m` of one of `objects` (a mesh and its
/// `T_world_object`), i.e. a tracked object accounts for it.
pub fn explained_by(
    points: &[Vec3],
    objects: &[(&crate::sdf::MeshSdf, Pose)],
    margin_m: f64,
) -> Vec<bool> {
    let inverses: Vec<(&crate::sdf::MeshSdf, Pose)> =
        objects.iter().map(|(s, p)| (*s, p.inverse())).collect();
    points
        .iter()
        .map(|p| {
            inverses.iter().any(|(s, inv)| {
                let q = inv.transform_point(&(*p).into()).coords;
                s.closest_within(&q, margin_m).is_some()
            })
        })
        .collect()
}

/// Voxel of the arm's clustering (m): two points in 26-neighbouring cells join. The search's
/// cloud is downsampled to a few thousand points (voxels of about 1 cm), so at 1 cm the
/// forearm and the hand often fell apart at the wrist, and the forearm alone was taken for the
/// arm: the hand was then placed on it, 25 cm from the true one (the bench's scene at 1.1×,
/// three noise seeds in five, `cli/examples/search_scene.rs`).
const CLUSTER_VOXEL_M: f64 = 0.02;

/// Most points the first stage (every hypothesis, fingers held) fits on.
const COARSE_POINTS: usize = 600;

/// Hypotheses the second stage fits whole.
const STAGE2: usize = 4;

/// The three canonical poses: open, relaxed, power grasp.
fn canonical(side: Side, k: usize) -> [Vec3; 15] {
    crate::hand::closed_joints(side, [0.0, 0.45, 0.9][k.min(2)])
}

/// Finds the hand in `points` (world, m) from no prior. `hand` is the model to fit (its pose
/// is overwritten with the result, or left at the best hypothesis on failure); `table` is
/// `T_world_table`; `explained[i]` is true where a tracked object accounts for `points[i]`
/// (missing entries are false). Explained points are not searched for the arm, but they do
/// support the hand's surface (an object hides the side of the hand that touches it).
///
/// # Errors
/// [`NotAcquired`] says why nothing was found.
pub fn acquire_hand(
    hand: &mut HandState,
    points: &[Vec3],
    table: &Pose,
    explained: &[bool],
    opts: &AcquireOptions,
    pace: &dyn Pace,
) -> Result<Acquired, NotAcquired> {
    search(hand, points, table, explained, opts, None, pace).map(|(a, _)| a)
}

/// [`acquire_hand`] at several sizes, the subject's being unknown: each of `sizes` multiplies
/// the global scale of `hand`'s shape (and the hand length the search places the wrist by);
/// they are tried in order until one scores [`AcquireOptions::good_score`] or better, and the
/// best score wins. A model larger than the subject's hand fits it palm-for-back
/// about as well as the right way up, and the search then often chose the flipped pose
/// (`cli/examples/search_scene.rs --hand-scale 0.9`: 5 of 8 slots at the model's size, none
/// at 0.9×, whose right poses also score better than the flipped one did). `hand` ends at the
/// winning shape and pose; the second value is that shape's global scale.
///
/// # Errors
/// The last size's [`NotAcquired`] when no size finds a hand.
pub fn acquire_sized(
    hand: &mut HandState,
    points: &[Vec3],
    table: &Pose,
    explained: &[bool],
    opts: &AcquireOptions,
    sizes: &[f64],
    pace: &dyn Pace,
) -> Result<(Acquired, f64), NotAcquired> {
    let base = *hand.shape();
    let mut best: Option<(Acquired, f64)> = None;
    let mut last = NotAcquired::NoArm;
    for &k in sizes {
        let mut shape = base;
        shape.scale = base.scale * k;
        hand.set_shape(&shape);
        let o = AcquireOptions {
            hand_length_m: opts.hand_length_m * k,
            ..*opts
        };
        match acquire_hand(hand, points, table, explained, &o, pace) {
            Ok(a) => {
                if best.as_ref().is_none_or(|(b, _)| a.score < b.score) {
                    best = Some((a, shape.scale));
                }
                if a.score <= opts.good_score {
                    break;
                }
            }
            Err(e) => last = e,
        }
    }
    let Some((a, scale)) = best else {
        hand.set_shape(&base);
        return Err(last);
    };
    let mut shape = base;
    shape.scale = scale;
    hand.set_shape(&shape);
    hand.set_pose(a.pose);
    Ok((a, scale))
}

/// Checks a tracked hand (`tracked`, its pose on this cloud) against a fresh search on the
/// same cloud, as [`acquire_hand`] does it: the tracked pose joins the search's last stage as
/// one more candidate, fitted and scored the same way on the same points. A track that
/// started from a wrong acquisition explains its points about as well as it did then, so no
/// loss test fires; a search on a later view scores the right hand better. `hand` ends at the
/// search's best pose.
///
/// # Errors
/// [`NotAcquired`] when the search finds nothing on this cloud.
pub fn check_hand(
    hand: &mut HandState,
    points: &[Vec3],
    table: &Pose,
    explained: &[bool],
    tracked: HandPose,
    opts: &AcquireOptions,
    pace: &dyn Pace,
) -> Result<Checked, NotAcquired> {
    let (found, seed) = search(hand, points, table, explained, opts, Some(tracked), pace)?;
    let (tracked, tracked_score) = seed.ok_or(NotAcquired::NoArm)?;
    hand.set_pose(tracked);
    let kt = hand.keypoints();
    hand.set_pose(found.pose);
    let kf = hand.keypoints();
    let gap = crate::metrics::mpjpe(&kt, &kf);
    Ok(Checked {
        found,
        tracked,
        tracked_score,
        keypoint_gap_m: gap,
    })
}

/// The search; with `seed`, that pose is also fitted in the last stage, and comes back
/// fitted with its score.
fn search(
    hand: &mut HandState,
    points: &[Vec3],
    table: &Pose,
    explained: &[bool],
    opts: &AcquireOptions,
    seed: Option<HandPose>,
    pace: &dyn Pace,
) -> Result<(Acquired, Option<(HandPose, f64)>), NotAcquired> {
    let inv = table.inverse();
    let at_boundary = |p: &Vec3| near_boundary(&inv, opts, p);
    let arm = find_arm(points, &inv, explained, opts)?;
    let end = HandEnd::of_arm(&arm, &at_boundary);
    let local: Vec<Vec3> = arm
        .iter()
        .filter(|p| (*p - end.tip).norm() < opts.hand_length_m + 0.02)
        .copied()
        .collect();
    // Model-to-data support: every measured point near the hand end, objects' included.
    let support = Support::new(
        points
            .iter()
            .filter(|p| (*p - end.tip).norm() < opts.hand_length_m + 0.05)
            .copied(),
        opts.support_m,
    );
    let fit = Fitting {
        local,
        support,
        opts,
        jopts: JointOptions {
            max_iterations: opts.iterations,
            ..JointOptions::default()
        },
        pace,
    };
    let (coarse, hypotheses) = fit.coarse(hand, &end);
    // Stage 2: the best few, everything, coarse to fine.
    let mut best: Option<(f64, HandPose, f64, f64)> = None;
    for (_, start) in coarse.iter().take(STAGE2) {
        let (sc, share, rms) = fit.whole(hand, *start);
        if best.as_ref().is_none_or(|b| sc < b.0) {
            best = Some((sc, hand.pose, share, rms));
        }
    }
    let seeded = seed.map(|start| {
        let (sc, _, _) = fit.whole(hand, start);
        (hand.pose, sc)
    });
    let Some((sc, pose, share, rms)) = best else {
        return Err(NotAcquired::NoArm);
    };
    hand.set_pose(pose);
    if share < opts.min_inlier_share {
        return Err(NotAcquired::PoorFit(share));
    }
    Ok((
        Acquired {
            pose,
            inlier_share: share,
            rms_m: rms,
            hypotheses,
            score: sc,
        },
        seeded,
    ))
}

/// Whether `p` (world, m) lies within [`AcquireOptions::boundary_m`] of a side face or the
/// top of the workspace crop; `inv` is `T_table_world`.
fn near_boundary(inv: &Pose, opts: &AcquireOptions, p: &Vec3) -> bool {
    let q = inv.transform_point(&(*p).into()).coords;
    (q.x - opts.workspace_min.x) < opts.boundary_m
        || (opts.workspace_max.x - q.x) < opts.boundary_m
        || (q.y - opts.workspace_min.y) < opts.boundary_m
        || (opts.workspace_max.y - q.y) < opts.boundary_m
        || (opts.workspace_max.z - q.z) < opts.boundary_m
}

/// The arm (world, m): the first cluster of at least [`AcquireOptions::min_points`] of the
/// unexplained points above the table that touches the workspace boundary; `inv` is
/// `T_table_world`.
fn find_arm(
    points: &[Vec3],
    inv: &Pose,
    explained: &[bool],
    opts: &AcquireOptions,
) -> Result<Vec<Vec3>, NotAcquired> {
    let free: Vec<Vec3> = points
        .iter()
        .enumerate()
        .filter(|(i, p)| {
            let q = inv.transform_point(&(**p).into()).coords;
            q.z > 0.012 && !explained.get(*i).copied().unwrap_or(false)
        })
        .map(|(_, p)| *p)
        .collect();
    crate::cloud::voxel_clusters(&free, CLUSTER_VOXEL_M, &|p| *p)
        .into_iter()
        .filter(|c| c.len() >= opts.min_points)
        .find(|c| c.iter().any(|p| near_boundary(inv, opts, p)))
        .ok_or(NotAcquired::NoArm)
}

/// The hand end of the arm (world, m).
struct HandEnd {
    /// The arm's principal axis (unit), pointing away from the boundary towards the hand.
    axis: Vec3,
    /// The arm's farthest extent along `axis` from its mean: the end of the fingers.
    tip: Vec3,
}

impl HandEnd {
    /// The end of `arm` away from its points `near_boundary` (where it enters the workspace).
    fn of_arm(arm: &[Vec3], near_boundary: &dyn Fn(&Vec3) -> bool) -> Self {
        // Principal axis.
        let n = arm.len() as f64;
        let mean: Vec3 = arm.iter().sum::<Vec3>() / n;
        let mut cov = nalgebra::Matrix3::zeros();
        for p in arm {
            let d = p - mean;
            cov += d * d.transpose();
        }
        let eig = nalgebra::SymmetricEigen::new(cov / n);
        let mut best_i = 0;
        for i in 1..3 {
            if eig.eigenvalues[i] > eig.eigenvalues[best_i] {
                best_i = i;
            }
        }
        let mut axis: Vec3 = eig.eigenvectors.column(best_i).into();
        // Towards the end away from the boundary: the boundary points' mean lies behind.
        let entry: Vec<&Vec3> = arm.iter().filter(|p| near_boundary(p)).collect();
        let entry_mean: Vec3 = entry.iter().copied().sum::<Vec3>() / entry.len().max(1) as f64;
        if (mean - entry_mean).dot(&axis) < 0.0 {
            axis = -axis;
        }
        let end = arm
            .iter()
            .map(|p| (p - mean).dot(&axis))
            .fold(f64::MIN, f64::max);
        Self {
            axis,
            tip: mean + axis * end,
        }
    }
}

/// Fits and scores the search's candidate poses on the points near the hand end.
struct Fitting<'a> {
    /// The arm's points within a hand length of the end (world, m).
    local: Vec<Vec3>,
    /// Every measured point near the end, for the model-to-data term.
    support: Support,
    opts: &'a AcquireOptions,
    /// The solver's settings (the search's iteration count).
    jopts: JointOptions,
    pace: &'a dyn Pace,
}

impl Fitting<'_> {
    /// A fit's score (lower is better): the share of its points left unexplained, plus
    /// 10 × its RMS (m), plus the weighted share of `h`'s surface no measured point supports.
    fn score(&self, share: f64, rms: f64, h: &HandState) -> f64 {
        let fit = (1.0 - share) + rms * 10.0;
        let bare = if self.opts.support_weight > 0.0 {
            self.opts.support_weight * self.support.unsupported_share(&h.posed.vertices, 4)
        } else {
            0.0
        };
        fit + bare
    }

    /// Stage 1: every hypothesis, global pose only (fingers held), at a 40 mm gate, on at most
    /// `COARSE_POINTS` of the local points (evenly strided): a 40 mm gate needs no density.
    /// Returns the fitted poses with their scores, best first, and how many were fitted.
    fn coarse(&self, hand: &mut HandState, end: &HandEnd) -> (Vec<(f64, HandPose)>, usize) {
        let axis = end.axis;
        // A frame about the axis: u ⟂ axis, w = axis × u.
        let helper = if axis.z.abs() < 0.9 {
            Vec3::z()
        } else {
            Vec3::x()
        };
        let u = axis.cross(&helper).normalize();
        let w = axis.cross(&u);
        let side = hand.model.side;
        let j0 = hand.shaped.joints[0];
        let stride = self.local.len().div_ceil(COARSE_POINTS).max(1);
        let sparse: Vec<Vec3> = self.local.iter().step_by(stride).copied().collect();
        let mut coarse: Vec<(f64, HandPose)> = Vec::new();
        let mut hypotheses = 0;
        for back in [1.0, 0.85] {
            let wrist = end.tip - axis * (self.opts.hand_length_m * back);
            for roll in 0..8 {
                let a = f64::from(roll) * std::f64::consts::FRAC_PI_4;
                // Hand x (fingers) along the axis; hand z (back of the hand) turned about it.
                let z = u * a.cos() + w * a.sin();
                let y = z.cross(&axis);
                let r =
                    nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
                        axis, y, z,
                    ]));
                let rq = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
                for k in 0..3 {
                    let pose = HandPose {
                        global: rq.scaled_axis(),
                        joints: canonical(side, k),
                        trans: wrist - rq * j0,
                    };
                    self.pace.checkpoint();
                    hand.set_pose(pose);
                    let o = JointOptions {
                        gate: 0.04,
                        freeze_fingers: true,
                        max_iterations: 4,
                        ..self.jopts
                    };
                    let rep = crate::joint::solve_joint(
                        Some(hand),
                        &mut [],
                        &sparse,
                        &crate::joint::HandHistory::default(),
                        &o,
                    );
                    hypotheses += 1;
                    let share = rep.hand.inliers as f64 / sparse.len().max(1) as f64;
                    coarse.push((self.score(share, rep.hand.rms_m, hand), hand.pose));
                }
            }
        }
        coarse.sort_by(|a, b| a.0.total_cmp(&b.0));
        (coarse, hypotheses)
    }

    /// Fits the whole hand from `start` on the local points, coarse to fine (40, 20 and
    /// 10 mm gates); `hand` ends at the fitted pose. Returns its score, inlier share and
    /// RMS (m).
    fn whole(&self, hand: &mut HandState, start: HandPose) -> (f64, f64, f64) {
        self.pace.checkpoint();
        hand.set_pose(start);
        let rep = solve_joint_coarse_to_fine(
            Some(hand),
            &mut [],
            &self.local,
            &self.jopts,
            &[0.04, 0.02, 0.01],
        );
        let share = rep.hand.inliers as f64 / self.local.len().max(1) as f64;
        (
            self.score(share, rep.hand.rms_m, hand),
            share,
            rep.hand.rms_m,
        )
    }
}

/// Refines an acquired `pose` on a newer cloud (`points`, world, m; `explained[i]` true where
/// a tracked object accounts for `points[i]`, as in [`acquire_hand`]; those are left out):
/// acquisition runs off the tracker's path, so its result is some sets old when it arrives.
/// The pose first follows the hand (translation-only ICP steps on the unexplained points near
/// it); then the points within 0.75 hand lengths of its palm are fitted coarse-to-fine (30, 15
/// and 10 mm gates).
///
/// # Errors
/// [`NotAcquired::PoorFit`] when too few of those points lie on the refined hand.
pub fn refine_hand(
    hand: &mut HandState,
    points: &[Vec3],
    explained: &[bool],
    pose: HandPose,
    opts: &AcquireOptions,
    pace: &dyn Pace,
) -> Result<Acquired, NotAcquired> {
    hand.set_pose(pose);
    // The unexplained points near the hand (world, m): within `reach` hand lengths of the
    // palm's middle (wrist 0 and middle MCP 9), and not behind the wrist (the forearm).
    let near = |hand: &HandState, reach: f64| -> Vec<Vec3> {
        let kp = hand.keypoints();
        let centre = (kp[0] + kp[9]) * 0.5;
        let forward = (kp[9] - kp[0]).normalize();
        points
            .iter()
            .enumerate()
            .filter(|(i, p)| {
                !explained.get(*i).copied().unwrap_or(false)
                    && (*p - centre).norm() < opts.hand_length_m * reach
                    && (*p - kp[0]).dot(&forward) > -0.01
            })
            .map(|(_, p)| *p)
            .collect()
    };
    // Follow the hand first: the search's pose is some sets old, and a hand entering the
    // workspace moves several cm in that time, beyond the solver's 30 mm gate. Translation
    // only (ICP's mean residual, data to model, residuals under `FOLLOW_GATE_M`), re-selecting
    // the points near the hand each step, until a step is under 2 mm.
    for _ in 0..FOLLOW_STEPS {
        pace.checkpoint();
        let around = near(hand, 1.0);
        let mut sum = Vec3::zeros();
        let mut n = 0usize;
        for p in &around {
            if let Some(c) = hand.sdf().closest_within(p, FOLLOW_GATE_M) {
                sum += p - c.point;
                n += 1;
            }
        }
        if n < opts.min_points / 2 {
            break;
        }
        let step = sum / n as f64;
        let mut moved = hand.pose;
        moved.trans += step;
        hand.set_pose(moved);
        if step.norm() < 0.002 {
            break;
        }
    }
    let local = near(hand, 0.75);
    if local.len() < opts.min_points / 2 {
        return Err(NotAcquired::PoorFit(0.0));
    }
    let jopts = JointOptions {
        max_iterations: opts.iterations,
        ..JointOptions::default()
    };
    pace.checkpoint();
    let rep = solve_joint_coarse_to_fine(Some(hand), &mut [], &local, &jopts, &[0.03, 0.015, 0.01]);
    let share = rep.hand.inliers as f64 / local.len().max(1) as f64;
    if share < opts.min_inlier_share {
        return Err(NotAcquired::PoorFit(share));
    }
    Ok(Acquired {
        pose: hand.pose,
        inlier_share: share,
        rms_m: rep.hand.rms_m,
        hypotheses: 1,
        score: 0.0,
    })
}
