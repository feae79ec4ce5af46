//! The subject's hand shape in the daemon: tracked sets are collected after acquisition, the
//! shape is estimated over them jointly in the hand worker ([`dexrig_fit::calibrate`]), and
//! then frozen, applied to the tracked hand and to later searches, and saved to
//! `[hand] shape_file`.
//!
//! Also the hand worker's jobs: acquisition searches and refinements, and the shape estimate.

use std::sync::Mutex;

use dexrig_fit::acquire::{Acquired, Checked, NotAcquired};
use dexrig_fit::calibrate::{ShapeEstimate, ShapeSet};
use dexrig_fit::hand::{HandPose, HandShape};
use dexrig_fit::joint::HandState;
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::sdf::MeshSdf;

use crate::config::HandSpec;
use crate::stats::{HandShapeReport, RunStats, ShapeState};

/// Tracked sets the estimate is solved over.
pub const SHAPE_SETS: usize = 8;
/// Tracked sets after (re-)acquisition before the first is collected (the fit settles).
const SETTLE_SETS: u32 = 20;
/// Tracked sets between two collected ones: 8 sets span about 3 s of a 30 fps rig, so the
/// poses differ (an approach, a grasp).
const EVERY_SETS: u32 = 12;
/// Points near the hand kept per set.
const MAX_POINTS_PER_SET: usize = 2000;
/// Estimates tried before the model's own shape is kept.
const MAX_ATTEMPTS: u32 = 3;
/// A collected set's hand must fit with at least this confidence (against its own history)…
const MIN_CONFIDENCE: f64 = 0.5;
/// … and an RMS residual at most this (m): a hand caught in a wrong pose (fingers in the wrong
/// place after a poor acquisition) fits at 5–7 mm, a good fit of another subject's hand at
/// 3–4 mm with D415 noise.
const MAX_RMS_M: f64 = 0.004;
/// Sizes (factors on the model's global scale) a search tries while the subject's shape is
/// unknown: the best score wins (`cli/examples/search_scene.rs --sizes`: the WebXR hand at
/// 0.9×, 1.0× and 1.1× came out at 0.85, 0.85 and 1.00, no search wrong in 15; at the model's
/// size alone the 0.9× hand was found palm-for-back in 5 of 8 slots).
pub const SEARCH_SIZES: [f64; 3] = [1.0, 0.85, 1.15];

/// A search or refinement's outcome: the hand, whether it was a refinement, and the global
/// scale of the shape it was found at (a search tries several sizes while the subject's shape
/// is still being estimated).
pub type FindResult = Result<(Acquired, bool, f64), NotAcquired>;

/// Work for the hand worker thread (one at a time, by value: the size of a variant does not
/// matter).
#[allow(clippy::large_enum_variant)]
pub enum Job {
    /// Search the set's unexplained points for the hand, or refine a found pose on them.
    Find {
        /// Set sequence.
        seq: u64,
        /// The set's fused cloud (m, world).
        points: Vec<Vec3>,
        /// Per point: a tracked object explains it (searched for no arm, refined on by no
        /// hand, but support for the hand's surface).
        explained: Vec<bool>,
        /// A pose to refine; `None`: search.
        refine: Option<HandPose>,
        /// For a search: the shape to start from.
        base: HandShape,
        /// For a search: the sizes to try, factors on `base`'s global scale
        /// (`dexrig_fit::acquire::acquire_sized`).
        sizes: Vec<f64>,
    },
    /// Check the tracked hand against a fresh search on the set's points
    /// (`dexrig_fit::acquire::check_hand`).
    Check {
        /// Set sequence.
        seq: u64,
        /// The set's fused cloud (m, world).
        points: Vec<Vec3>,
        /// Per point: a tracked object explains it.
        explained: Vec<bool>,
        /// The tracker's hand pose on this set.
        tracked: HandPose,
    },
    /// Estimate the subject's shape over tracked sets.
    Shape {
        /// The sets.
        sets: Vec<ShapeSet>,
        /// The shape they were tracked with.
        start: HandShape,
    },
}

/// What a search, refine or check cost the hand worker.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Cost {
    /// Its working time (ms, the worker's clock): from the job's start to its end, less the
    /// time it waited for the tracker at its checkpoints.
    pub ms: f64,
    /// Candidate poses it fitted ([`dexrig_fit::acquire::Pace`] checkpoints).
    pub candidates: u64,
    /// Checkpoints at which it waited for the tracker to finish a set.
    pub paused: u64,
    /// Time it waited there (ms).
    pub paused_ms: f64,
    /// A search from nothing, or a check's fresh search; false for a refine. (One that found
    /// no arm fits no candidate and is not counted as a search.)
    pub search: bool,
}

/// What the hand worker sends back (with the time it took, ms).
#[allow(clippy::large_enum_variant)]
pub enum Done {
    /// A search or refinement on set `seq`.
    Find(u64, Cost, FindResult),
    /// A check of the tracked hand on set `seq`.
    Check(u64, Cost, Result<Checked, NotAcquired>),
    /// A shape estimate.
    Shape(
        f64,
        Result<ShapeEstimate, dexrig_fit::calibrate::ShapeError>,
    ),
}

/// An estimate is taken when it lowers the joint energy over its sets by at least 2 % and no
/// parameter sits at its bound ([`dexrig_fit::calibrate::ShapeOptions::at_bounds`]: the solve
/// clamps there, so the data wanted more than the model allows).
pub fn shape_accepted(e: &ShapeEstimate) -> bool {
    e.shape.is_finite()
        && e.energy_after < 0.98 * e.energy_before
        && dexrig_fit::calibrate::ShapeOptions::default()
            .at_bounds(&e.shape)
            .is_empty()
}

/// The tracked hand after a set's fit, as the shape collection judges it.
#[derive(Clone, Copy)]
pub struct TrackedHand<'a> {
    /// The hand.
    pub state: &'a HandState,
    /// Declared lost this set.
    pub lost: bool,
    /// Its confidence (against its own history, 0–1).
    pub confidence: f64,
    /// RMS residual of its points (m).
    pub rms_m: f64,
}

/// Where the shape stands.
pub struct ShapeProgress {
    report: HandShapeReport,
    /// The configured shape the estimate starts from.
    start: HandShape,
    sets: Vec<ShapeSet>,
    tracked_run: u32,
    attempts: u32,
    busy: bool,
}

impl ShapeProgress {
    /// From the configured hand: loaded, fixed, or to be estimated.
    pub fn new(hand: &HandSpec) -> Self {
        let state = if hand.shape_loaded {
            ShapeState::Loaded
        } else if hand.estimate_shape {
            ShapeState::Estimating
        } else {
            ShapeState::Fixed
        };
        Self {
            start: hand.shape,
            report: HandShapeReport {
                state,
                shape: hand.shape,
                ..HandShapeReport::default()
            },
            sets: Vec::new(),
            tracked_run: 0,
            attempts: 0,
            busy: false,
        }
    }

    /// The shape and its state, for `/fit/poses` and the summary.
    pub fn report(&self) -> &HandShapeReport {
        &self.report
    }

    /// The shape a search's sizes ([`ShapeProgress::search_sizes`]) scale: while the shape
    /// is being estimated, the configured one (the size found by the last search is not a
    /// base for the next: sizes would compound, 0.85 × 0.85 after one re-acquisition); else
    /// the shape in use.
    pub fn search_base(&self) -> HandShape {
        if self.report.state == ShapeState::Estimating {
            self.start
        } else {
            self.report.shape
        }
    }

    /// The sizes a search tries: several while the subject's shape is being estimated (its
    /// size unknown), else the shape's own.
    pub fn search_sizes(&self) -> Vec<f64> {
        if self.report.state == ShapeState::Estimating {
            SEARCH_SIZES.to_vec()
        } else {
            vec![1.0]
        }
    }

    /// A hand acquired at global scale `scale`: while the shape is being estimated, the
    /// estimate starts from that size (sets collected at another are dropped).
    pub fn sized(&mut self, scale: f64, stats: &Mutex<RunStats>) {
        if self.report.state == ShapeState::Estimating && scale != self.report.shape.scale {
            self.report.shape.scale = scale;
            self.discard_sets();
            if let Ok(mut st) = stats.lock() {
                st.hand_shape = self.report.clone();
            }
        }
    }

    /// Takes the shape and its state from a snapshot (`/fit/state`): sets collected before
    /// it are not in the snapshot, so collection starts again.
    pub fn restore(&mut self, report: HandShapeReport) {
        self.report = report;
        self.discard_sets();
        self.busy = false;
    }

    /// Forgets the sets collected so far: the hand they were tracked on was a wrong one.
    pub fn discard_sets(&mut self) {
        self.sets.clear();
        self.tracked_run = 0;
    }

    /// After a set is fitted: collects it when the hand is tracked well, and returns the
    /// estimate's job (the sets move into it) once enough are in and the hand worker is idle.
    ///
    /// The points come from the cameras' clouds before downsampling (`parts`, m, in the frame
    /// of `table`, `T_world_table`, as fusion crops them): the estimate wants the hand's
    /// surface at full density, and runs off the critical path. Only points in the posed
    /// hand's bounding box (plus the gate) are queried.
    pub fn observe(
        &mut self,
        hand: Option<TrackedHand<'_>>,
        parts: &[&[Vec3]],
        table: &Pose,
        objects: &[(&MeshSdf, Pose)],
        worker_idle: bool,
    ) -> Option<Job> {
        if self.report.state != ShapeState::Estimating || self.busy {
            return None;
        }
        let Some(TrackedHand {
            state: h,
            confidence,
            rms_m,
            ..
        }) = hand.filter(|t| !t.lost)
        else {
            self.tracked_run = 0;
            return None;
        };
        self.tracked_run += 1;
        if self.sets.len() < SHAPE_SETS
            && self.tracked_run >= SETTLE_SETS
            && (self.tracked_run - SETTLE_SETS).is_multiple_of(EVERY_SETS)
            && confidence >= MIN_CONFIDENCE
            && rms_m <= MAX_RMS_M
        {
            let points = near_hand(h, parts, table, objects);
            if points.len() >= 50 {
                self.sets.push(ShapeSet {
                    points,
                    pose: h.pose,
                });
            }
        }
        if self.sets.len() < SHAPE_SETS || !worker_idle {
            return None;
        }
        self.busy = true;
        Some(Job::Shape {
            sets: std::mem::take(&mut self.sets),
            start: self.report.shape,
        })
    }

    /// The job [`ShapeProgress::observe`] returned could not be sent: collect again.
    pub fn not_sent(&mut self) {
        self.busy = false;
    }

    /// The worker's estimate: frozen and applied to `hand` when it lowers the energy (and
    /// saved to `[hand] shape_file`), else tried again on new sets, up to 3 times.
    pub fn finish(
        &mut self,
        seq: u64,
        ms: f64,
        r: Result<ShapeEstimate, dexrig_fit::calibrate::ShapeError>,
        hand: Option<&mut HandState>,
        spec: &HandSpec,
        stats: &Mutex<RunStats>,
    ) {
        self.busy = false;
        self.attempts += 1;
        match r {
            Ok(e) if shape_accepted(&e) => {
                let s = e.shape;
                tracing::info!(
                    "set {seq}: hand shape estimated over {SHAPE_SETS} sets ({} points) in {ms:.0} ms: scale {:.3}, palm {:.3}, girth {:.3}, fingers {:.3?}; energy {:.3e} → {:.3e}, on-hand share {:.2} → {:.2}; frozen",
                    e.points,
                    s.scale,
                    s.palm,
                    s.girth,
                    s.fingers,
                    e.energy_before,
                    e.energy_after,
                    e.inlier_share.0,
                    e.inlier_share.1
                );
                if let Some(h) = hand {
                    h.set_shape(&s);
                }
                self.report = HandShapeReport {
                    state: ShapeState::Estimated,
                    shape: s,
                    sets: SHAPE_SETS,
                    energy_before: e.energy_before,
                    energy_after: e.energy_after,
                    refused_at_bounds: std::mem::take(&mut self.report.refused_at_bounds),
                };
                if let Some(path) = &spec.shape_file {
                    let rec = crate::shape_file::ShapeRecord {
                        model: spec.model_name.clone(),
                        side: if spec.model.side == dexrig_fit::hand::Side::Left {
                            "left".into()
                        } else {
                            "right".into()
                        },
                        shape: s,
                        sets: SHAPE_SETS,
                        points: e.points,
                        energy_before: e.energy_before,
                        energy_after: e.energy_after,
                    };
                    match crate::shape_file::save(path, &rec) {
                        Ok(()) => tracing::info!("hand shape saved to {}", path.display()),
                        Err(err) => tracing::warn!("hand shape not saved: {err}"),
                    }
                }
            }
            other => {
                let bounded = match &other {
                    Ok(e) => dexrig_fit::calibrate::ShapeOptions::default().at_bounds(&e.shape),
                    Err(_) => Vec::new(),
                };
                let why = match &other {
                    Ok(e) if !bounded.is_empty() => format!(
                        "{} at {} bounds (scale {:.3}, palm {:.3}, girth {:.3}, fingers {:.3?})",
                        bounded.join(", "),
                        if bounded.len() == 1 { "its" } else { "their" },
                        e.shape.scale,
                        e.shape.palm,
                        e.shape.girth,
                        e.shape.fingers
                    ),
                    Ok(e) => format!(
                        "energy {:.3e} → {:.3e}, not 2 % lower",
                        e.energy_before, e.energy_after
                    ),
                    Err(err) => err.to_string(),
                };
                self.report.refused_at_bounds = bounded.iter().map(|s| (*s).to_owned()).collect();
                if self.attempts >= MAX_ATTEMPTS {
                    tracing::info!(
                        "hand shape: estimate {} of {MAX_ATTEMPTS} not taken ({why}); the shape it started from is kept",
                        self.attempts
                    );
                    self.report.state = ShapeState::Kept;
                } else {
                    tracing::info!(
                        "hand shape: estimate {} not taken ({why}); collecting new sets",
                        self.attempts
                    );
                }
            }
        }
        if let Ok(mut st) = stats.lock() {
            st.hand_shape = self.report.clone();
        }
    }
}

/// Points (world frame) within the estimate's coarse gate of the posed hand and not nearer an
/// object (at most [`MAX_POINTS_PER_SET`], evenly spread); `parts` are in the frame of `table`.
fn near_hand(
    h: &HandState,
    parts: &[&[Vec3]],
    table: &Pose,
    objects: &[(&MeshSdf, Pose)],
) -> Vec<Vec3> {
    let gate = dexrig_fit::calibrate::ShapeOptions::default().gates_m[0];
    let mut lo = Vec3::repeat(f64::INFINITY);
    let mut hi = Vec3::repeat(f64::NEG_INFINITY);
    for v in &h.posed.vertices {
        lo = lo.inf(v);
        hi = hi.sup(v);
    }
    let (lo, hi) = (lo.add_scalar(-gate), hi.add_scalar(gate));
    let in_box: Vec<Vec3> = parts
        .iter()
        .flat_map(|p| p.iter())
        .map(|q| table.transform_point(&(*q).into()).coords)
        .filter(|p| (0..3).all(|i| p[i] >= lo[i] && p[i] <= hi[i]))
        .collect();
    let stride = in_box.len().div_ceil(4 * MAX_POINTS_PER_SET).max(1);
    let inv: Vec<(&MeshSdf, Pose)> = objects.iter().map(|(s, p)| (*s, p.inverse())).collect();
    let mut points: Vec<Vec3> = in_box
        .iter()
        .step_by(stride)
        .filter(|p| {
            let Some(c) = h.sdf().closest_within(p, gate) else {
                return false;
            };
            // Not an object's point (contact regions go to the nearer model).
            !inv.iter().any(|(s, i)| {
                let q = i.transform_point(&(**p).into()).coords;
                s.closest_within(&q, c.distance.min(0.012)).is_some()
            })
        })
        .copied()
        .collect();
    if points.len() > MAX_POINTS_PER_SET {
        let k = points.len().div_ceil(MAX_POINTS_PER_SET);
        points = points.into_iter().step_by(k).collect();
    }
    points
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use dexrig_fit::hand::{default_hand, HandPose, Side};

    #[test]
    fn points_near_the_hand_come_back_in_the_world_frame_whatever_the_table() {
        let h = HandState::new(default_hand(Side::Right), &[0.0; 10], HandPose::default()).unwrap();
        // The table half a metre away and turned: fusion's points are in its frame.
        let table = Pose::from_parts(
            nalgebra::Translation3::new(0.3, -0.2, 0.5),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
        );
        let world: Vec<Vec3> = h.posed.vertices.iter().step_by(10).copied().collect();
        let in_table: Vec<Vec3> = world
            .iter()
            .map(|p| table.inverse().transform_point(&(*p).into()).coords)
            .collect();
        let got = near_hand(&h, &[&in_table], &table, &[]);
        assert_eq!(got.len(), world.len().min(MAX_POINTS_PER_SET));
        for p in &got {
            assert!(
                world.iter().any(|w| (w - p).norm() < 1e-9),
                "{p:?} is not a hand point in the world frame"
            );
        }
    }

    /// The default right hand, its shape to be estimated.
    fn estimating_spec() -> HandSpec {
        HandSpec {
            model: default_hand(Side::Right),
            betas: [0.0; 10],
            initial_params: None,
            model_name: "builtin".into(),
            shape: HandShape::from_betas(&[0.0; 10]),
            shape_file: None,
            shape_loaded: false,
            estimate_shape: true,
        }
    }

    /// An estimate that lowers the energy but leaves a parameter at its bound is refused, the
    /// shape it started from kept, and the parameter named in the report.
    #[test]
    fn an_estimate_at_its_bounds_is_refused_and_reported() {
        let spec = estimating_spec();
        let stats = Mutex::new(RunStats::new(1, 0));
        let estimate = |palm: f64| ShapeEstimate {
            shape: HandShape {
                scale: 1.1,
                palm,
                ..HandShape::from_betas(&[0.0; 10])
            },
            poses: Vec::new(),
            energy_before: 2e-5,
            energy_after: 1e-5,
            inlier_share: (0.8, 0.9),
            iterations: 30,
            points: 1000,
        };
        let mut p = ShapeProgress::new(&spec);
        assert!(!shape_accepted(&estimate(1.25)));
        p.finish(10, 1.0, Ok(estimate(1.25)), None, &spec, &stats);
        assert_ne!(p.report().state, ShapeState::Estimated);
        assert_eq!(p.report().shape.palm, 1.0, "the starting shape is kept");
        assert_eq!(p.report().refused_at_bounds, vec!["palm".to_owned()]);
        // The same estimate inside the bounds is taken.
        assert!(shape_accepted(&estimate(1.2)));
        p.finish(20, 1.0, Ok(estimate(1.2)), None, &spec, &stats);
        assert_eq!(p.report().state, ShapeState::Estimated);
        assert_eq!(p.report().shape.palm, 1.2);
    }

    /// While the shape is estimated, each search's sizes scale the configured shape, not the
    /// size the last search found (they compounded to 0.72 after one re-acquisition).
    #[test]
    fn search_sizes_do_not_compound() {
        let spec = estimating_spec();
        let stats = Mutex::new(RunStats::new(1, 0));
        let mut p = ShapeProgress::new(&spec);
        p.sized(0.85, &stats);
        assert_eq!(p.report().shape.scale, 0.85);
        assert_eq!(p.search_base().scale, 1.0);
        assert!(p.search_sizes().len() > 1);
    }
}
