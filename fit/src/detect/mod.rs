//! Global 6D detection of a known mesh from depth alone: point-pair-feature voting (Drost et
//! al., CVPR 2010) with Vidal et al.'s refinements (Sensors 2018), each hypothesis refined and
//! verified by the tracker's own E_depth and by free space before it is accepted.
//!
//! Frames: the model in its object frame, the scene and every returned pose in the world frame
//! (`T_world_object`); a single BOP view is a world frame equal to its camera's. Units: metres,
//! radians.
//!
//! | module | what |
//! |---|---|
//! | [`feature`] | the point-pair feature, its quantisation and the α angle |
//! | [`model`] | [`PpfModel`]: the mesh sampled with normals and its PPF hash table, built once |
//! | [`scene`] | [`DetectScene`]: points with normals from depth views, the supporting plane |
//! | [`vote`] | voting, peak extraction and pose clustering |
//! | [`verify`] | refinement (LM on E_depth) and the evidence score (support, free space) |
//!
//! Where this differs from the papers is written in BENCHMARKS.md ("Detection").

pub mod feature;
pub mod model;
pub mod scene;
pub mod verify;
pub mod vote;

pub use model::PpfModel;
pub use scene::DetectScene;
pub use verify::{verify, Effort, Evidence};

/// Coarsely ranked hypotheses refined fully, per detection asked for.
pub const FINE_PER_DETECTION: usize = 2;

use crate::math::Pose;
use crate::sdf::MeshSdf;

/// Why a detector could not be built.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The mesh gave too few surface samples to vote with.
    #[error("mesh {name}: only {samples} surface samples at {step_m:.4} m (need at least 4)")]
    TooFewSamples {
        /// The mesh's name.
        name: String,
        /// Samples kept.
        samples: usize,
        /// The sampling step (m).
        step_m: f64,
    },
    /// A parameter is out of its range.
    #[error("detector parameter {field}: {why}")]
    BadParameter {
        /// The field of [`DetectParams`].
        field: &'static str,
        /// What is wrong.
        why: String,
    },
}

/// Detector parameters. Relative sizes are fractions of the model's diameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectParams {
    /// Sampling step of model and scene, and the PPF distance step, relative to the diameter
    /// (Drost, Vidal: 0.05).
    pub sample_rel: f64,
    /// Angle bins of the feature's three angles and of α (Drost: 30, i.e. 12°).
    pub angle_bins: u32,
    /// Every this-many-th subsampled scene point is a reference point (Drost: 5).
    pub ref_stride: usize,
    /// Clustered hypotheses refined and verified, best-voted first.
    pub max_clusters: usize,
    /// Detections returned at most.
    pub max_detections: usize,
    /// Poses closer than this (relative to the diameter) and ...
    pub cluster_t_rel: f64,
    /// ... within this rotation (rad) join a cluster.
    pub cluster_r_rad: f64,
    /// A rendered model pixel is supported when its measured depth is within this (m).
    pub support_m: f64,
    /// A rendered model pixel is violated when its measured depth lies more than this (m)
    /// behind it (the camera sees through the model).
    pub free_space_m: f64,
    /// Association gates (m) of the refinement, coarse to fine.
    pub gates_m: [f64; 3],
    /// A detection needs at least this share of its rendered, unoccluded pixels supported.
    pub min_support: f64,
    /// A detection is refused when more than this share of its rendered pixels is violated.
    pub max_violation: f64,
}

impl Default for DetectParams {
    fn default() -> Self {
        Self {
            sample_rel: 0.05,
            angle_bins: 30,
            ref_stride: 8,
            max_clusters: 12,
            max_detections: 3,
            cluster_t_rel: 0.1,
            cluster_r_rad: 0.35,
            support_m: 0.01,
            free_space_m: 0.015,
            gates_m: [0.03, 0.015, 0.007],
            min_support: 0.3,
            max_violation: 0.15,
        }
    }
}

impl DetectParams {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`DetectError::BadParameter`] naming the field.
    pub fn validate(&self) -> Result<(), DetectError> {
        let bad = |field, why: &str| {
            Err(DetectError::BadParameter {
                field,
                why: why.to_string(),
            })
        };
        if !(self.sample_rel > 0.005 && self.sample_rel <= 0.5) {
            return bad("sample_rel", "must lie in (0.005, 0.5]");
        }
        if !(4..=180).contains(&self.angle_bins) {
            return bad("angle_bins", "must lie in 4..=180");
        }
        if self.ref_stride == 0 {
            return bad("ref_stride", "must be at least 1");
        }
        if self.max_clusters == 0 || self.max_detections == 0 {
            return bad(
                "max_clusters",
                "max_clusters and max_detections must be at least 1",
            );
        }
        for (f, v) in [
            ("cluster_t_rel", self.cluster_t_rel),
            ("cluster_r_rad", self.cluster_r_rad),
            ("support_m", self.support_m),
            ("free_space_m", self.free_space_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, "must be finite and positive");
            }
        }
        if self.gates_m.iter().any(|g| !(g.is_finite() && *g > 0.0)) {
            return bad("gates_m", "must be finite and positive");
        }
        if !(0.0..=1.0).contains(&self.min_support) || !(0.0..=1.0).contains(&self.max_violation) {
            return bad(
                "min_support",
                "min_support and max_violation must lie in [0, 1]",
            );
        }
        Ok(())
    }
}

/// One accepted detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// `T_world_object`.
    pub pose: Pose,
    /// Votes of the pose's cluster.
    pub votes: f64,
    /// The evidence at the refined pose.
    pub evidence: Evidence,
    /// Score in [0, 1] (BOP results' `score`): the supported share of the rendered,
    /// unoccluded model, less twice the violated share; below the best detection's, scaled by
    /// the share of its evidence rank, so scores order as the ranking does.
    pub score: f64,
}

/// Detects `model` (whose SDF is `sdf`) in `scene`: votes, clusters, refines and verifies the
/// best clusters, and returns up to `max_detections` accepted detections, best first, none
/// closer to a better one than the clustering threshold. Deterministic for any thread count.
pub fn detect(
    model: &PpfModel,
    sdf: &MeshSdf,
    scene: &DetectScene<'_>,
    params: &DetectParams,
) -> Vec<Detection> {
    let clusters = vote::vote(model, scene, params);
    // Every cluster refined coarsely and ranked by its evidence; the best few refined fully.
    let mut coarse: Vec<(usize, Evidence)> = clusters
        .iter()
        .take(params.max_clusters)
        .enumerate()
        .filter_map(|(i, c)| {
            verify::refine_and_verify(model, sdf, &c.pose, scene, params, Effort::Coarse)
                .map(|ev| (i, ev))
        })
        .collect();
    coarse.sort_by(|a, b| b.1.rank().total_cmp(&a.1.rank()).then(a.0.cmp(&b.0)));
    let mut out: Vec<Detection> = Vec::new();
    for (i, ev) in coarse
        .iter()
        .take(FINE_PER_DETECTION * params.max_detections)
    {
        let Some(ev) = verify::refine_and_verify(model, sdf, &ev.pose, scene, params, Effort::Fine)
        else {
            continue;
        };
        if !ev.accepted(params) {
            continue;
        }
        out.push(Detection {
            pose: ev.pose,
            votes: clusters[*i].votes,
            evidence: ev,
            score: ev.score(),
        });
    }
    out.sort_by(|a, b| b.evidence.rank().total_cmp(&a.evidence.rank()));
    // Scores ordered as the ranking: a later detection's score is scaled by its rank's share
    // of the best one's, so a reader that keeps the best-scored rows keeps the best-ranked.
    let best_rank = out.first().map_or(1.0, |d| d.evidence.rank().max(1e-9));
    for d in &mut out {
        d.score *= (d.evidence.rank() / best_rank).clamp(0.0, 1.0);
    }
    let mut kept: Vec<Detection> = Vec::new();
    let t_gate = params.cluster_t_rel * model.diameter();
    for d in out {
        let dup = kept
            .iter()
            .any(|k| crate::metrics::add_s_sampled(sdf, &k.pose, &d.pose, 300) < t_gate);
        if !dup {
            kept.push(d);
        }
        if kept.len() >= params.max_detections {
            break;
        }
    }
    kept
}

/// One object to find in a scene with others ([`detect_objects`]).
#[derive(Debug, Clone, Copy)]
pub struct Target<'a> {
    /// Its PPF model.
    pub model: &'a PpfModel,
    /// Its SDF.
    pub sdf: &'a MeshSdf,
    /// Instances to find at most.
    pub instances: usize,
}

/// Detects several objects in one scene, so that no depth explains two of them: each object's
/// candidates are found ([`detect`]); then, best rank first over all objects, a candidate is
/// verified again against the depth not yet explained and, if still accepted, taken, and the
/// pixels and points it explains are set apart ([`DetectScene::explain`]). An object left
/// without a detection is detected once more on what is left. Returns the detections per
/// target, best first. Deterministic.
pub fn detect_objects(
    targets: &[Target<'_>],
    scene: &mut DetectScene<'_>,
    params: &DetectParams,
) -> Vec<Vec<Detection>> {
    let mut out: Vec<Vec<Detection>> = vec![Vec::new(); targets.len()];
    let mut pending: Vec<(usize, Detection)> = Vec::new();
    for (k, t) in targets.iter().enumerate() {
        let p = DetectParams {
            max_detections: t.instances.max(1) + 1,
            ..*params
        };
        pending.extend(
            detect(t.model, t.sdf, scene, &p)
                .into_iter()
                .map(|d| (k, d)),
        );
    }
    for retry in [false, true] {
        if retry {
            for (k, t) in targets.iter().enumerate() {
                if out[k].is_empty() {
                    let p = DetectParams {
                        max_detections: t.instances.max(1),
                        ..*params
                    };
                    pending.extend(
                        detect(t.model, t.sdf, scene, &p)
                            .into_iter()
                            .map(|d| (k, d)),
                    );
                }
            }
        }
        pending.sort_by(|a, b| {
            b.1.evidence
                .rank()
                .total_cmp(&a.1.evidence.rank())
                .then(a.0.cmp(&b.0))
        });
        for (k, d) in std::mem::take(&mut pending) {
            let t = &targets[k];
            if out[k].len() >= t.instances.max(1) {
                continue;
            }
            let mut ev = verify(t.model, t.sdf, &d.pose, scene, params);
            ev.energy = d.evidence.energy;
            ev.inliers = d.evidence.inliers;
            if !ev.accepted(params) {
                continue;
            }
            scene.explain(t.sdf, &d.pose, params.support_m);
            out[k].push(Detection {
                evidence: ev,
                score: ev.score(),
                ..d
            });
        }
    }
    out
}
