//! VSD, the Visible Surface Discrepancy (bop_toolkit `pose_error.vsd`, `visib_mode="bop19"`,
//! `cost_type="step"`), with the BOP19+ defaults: δ = 15 mm, τ = 0.05 … 0.5 step 0.05,
//! distances normalised by the object diameter.
//!
//! Units: depth images are **z along the optical axis**; observed depth is passed as `u16`
//! millimetres or `f32` metres ([`DepthData`]), 0 (or ≤ 0, or non-finite) = no measurement;
//! everything internal is metres, so δ is 0.015 m and τ is a fraction of the diameter.
//!
//! Rendering is `dexrig_fit::render::render_depth`: pixel (u, v) is sampled at the integer
//! coordinates (BOP's `K` convention), a pixel is covered when all three barycentric
//! coordinates are ≥ 0, 1/z is interpolated barycentrically in screen space (the exact depth
//! of the triangle's plane on the pixel's ray, as OpenGL does), the nearest surface wins, the
//! buffer is `f32`, and triangles with a vertex nearer than `dexrig_fit::render::NEAR_M`
//! (0.05 m) are skipped. `tests/py/eval_reference.py` re-implements that rule.

use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::render::{render_depth, DepthImage as FitDepth, RenderItem};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::curve::arange;
use crate::geom::{CameraSpec, Pose7, Rigid, V3};
use crate::object::PreparedModel;
use crate::EvalError;

/// VSD's visibility tolerance δ (m): bop_toolkit's 15 mm (`vsd_deltas`, every dataset but
/// ITODD).
pub const VSD_DELTA_M: f64 = 0.015;

/// VSD's misalignment tolerances τ (fractions of the diameter): `np.arange(0.05, 0.51, 0.05)`.
pub fn vsd_taus() -> Vec<f64> {
    arange(0.05, 0.51, 0.05)
}

/// VSD's correctness thresholds (`correct_th`): `np.arange(0.05, 0.51, 0.05)`.
pub fn vsd_correct_ths() -> Vec<f64> {
    arange(0.05, 0.51, 0.05)
}

/// Observed depth samples, row-major.
#[derive(Debug, Clone, Copy)]
pub enum DepthData<'a> {
    /// Millimetres (a RealSense `z16` image).
    Millimetres(&'a [u16]),
    /// Metres.
    Metres(&'a [f32]),
}

/// An observed depth image (z along the optical axis), `width × height`, row-major.
#[derive(Debug, Clone, Copy)]
pub struct DepthImage<'a> {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// The samples.
    pub data: DepthData<'a>,
}

impl DepthImage<'_> {
    /// Number of samples the size calls for.
    fn len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    fn data_len(&self) -> usize {
        match self.data {
            DepthData::Millimetres(d) => d.len(),
            DepthData::Metres(d) => d.len(),
        }
    }

    /// Depth (m) at sample `i`: `mm / 1000` or the `f32` widened; missing (≤ 0, non-finite)
    /// → 0.
    fn depth_m(&self, i: usize) -> f64 {
        let d = match self.data {
            DepthData::Millimetres(d) => f64::from(d[i]) / 1000.0,
            DepthData::Metres(d) => f64::from(d[i]),
        };
        if d.is_finite() && d > 0.0 {
            d
        } else {
            0.0
        }
    }
}

/// Owned observed depth (for stores of images).
#[derive(Debug, Clone, PartialEq)]
pub enum OwnedDepth {
    /// Millimetres, row-major.
    Millimetres {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// Samples.
        data: Vec<u16>,
    },
    /// Metres, row-major.
    Metres {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// Samples.
        data: Vec<f32>,
    },
}

impl OwnedDepth {
    /// A borrowed view.
    pub fn view(&self) -> DepthImage<'_> {
        match self {
            OwnedDepth::Millimetres {
                width,
                height,
                data,
            } => DepthImage {
                width: *width,
                height: *height,
                data: DepthData::Millimetres(data),
            },
            OwnedDepth::Metres {
                width,
                height,
                data,
            } => DepthImage {
                width: *width,
                height: *height,
                data: DepthData::Metres(data),
            },
        }
    }
}

fn isometry(p: &Pose7) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[4], p[5], p[6]),
        UnitQuaternion::new_normalize(Quaternion::new(p[3], p[0], p[1], p[2])),
    )
}

fn fit_camera(camera: &CameraSpec) -> Camera {
    Camera {
        serial: camera.serial.clone(),
        intrinsics: Intrinsics {
            width: camera.width,
            height: camera.height,
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
        },
        pose: isometry(&camera.t_world_camera),
    }
}

/// Renders the model at `T_world_object = pose` into `camera`: depth (m, z along the optical
/// axis, 0 = no surface), row-major `width × height` (the rule in the module docs).
pub fn render_model_depth(
    model: &PreparedModel<'_>,
    camera: &CameraSpec,
    pose: &Pose7,
) -> Result<Vec<f32>, EvalError> {
    camera.validate()?;
    Rigid::from_pose7(pose)?;
    let cam = fit_camera(camera);
    let mut out = FitDepth::empty(camera.width, camera.height);
    render_depth(
        &cam,
        &[RenderItem {
            vertices: &model.render_vertices,
            faces: &model.model.faces,
            pose: isometry(pose),
        }],
        &mut out,
    );
    Ok(out.data)
}

/// bop_toolkit `misc.overlapping_sphere_projections`: whether the projections of two spheres
/// of `radius` centred at camera-frame `p1`, `p2` overlap (approximately).
pub fn overlapping_sphere_projections(radius: f64, p1: &V3, p2: &V3) -> bool {
    if p1[2] == 0.0 || p2[2] == 0.0 {
        return false;
    }
    let (u1, v1) = (p1[0] / p1[2], p1[1] / p1[2]);
    let (u2, v2) = (p2[0] / p2[2], p2[1] / p2[2]);
    let d = ((u1 - u2) * (u1 - u2) + (v1 - v2) * (v1 - v2)).sqrt();
    d < radius * (1.0 / p1[2] + 1.0 / p2[2])
}

/// VSD errors of the estimate `est` against the truth `gt` (both `T_world_object`) in
/// `camera` with the observed `depth`: one error in [0, 1] per τ of [`vsd_taus`].
///
/// As bop_toolkit `eval_calc_errors.py` + `pose_error.vsd` (BOP19): when the projected
/// bounding spheres (radius = diameter / 2) do not overlap, every error is 1. Otherwise the
/// model is rendered in both poses, the three depth images are turned into distance images
/// (`misc.depth_im_to_dist_im_fast`: `√((x−cx)/fx·d)² + ((y−cy)/fy·d)² + d²)`), visibility
/// masks follow `visibility.estimate_visib_mask_gt/_est` in mode `bop19` (the `f32`
/// difference `d_model − d_test ≤ δ`, or no measurement, where the model has a surface; the
/// estimate's mask also takes the truth's mask where the estimate has a surface), and
/// `e_τ = (#{p ∈ V_gt ∩ V_est : |D_gt − D_est| / diameter ≥ τ} + |V_gt ∪ V_est \ V_gt ∩ V_est|)
/// / |V_gt ∪ V_est|` (1 when the union is empty).
pub fn vsd_errors(
    model: &PreparedModel<'_>,
    camera: &CameraSpec,
    est: &Pose7,
    gt: &Pose7,
    depth: &DepthImage<'_>,
) -> Result<Vec<f64>, EvalError> {
    camera.validate()?;
    if depth.width != camera.width
        || depth.height != camera.height
        || depth.data_len() != depth.len()
    {
        return Err(EvalError::DepthSize {
            serial: camera.serial.clone(),
            expected: (camera.width, camera.height),
            got: (depth.width, depth.height, depth.data_len()),
        });
    }
    let taus = vsd_taus();
    let est_c = camera.camera_from_object(&Rigid::from_pose7(est)?)?;
    let gt_c = camera.camera_from_object(&Rigid::from_pose7(gt)?)?;
    let diameter = model.model.diameter_m;
    if !overlapping_sphere_projections(0.5 * diameter, &est_c.t, &gt_c.t) {
        return Ok(vec![1.0; taus.len()]);
    }
    let d_est = render_model_depth(model, camera, est)?;
    let d_gt = render_model_depth(model, camera, gt)?;
    let w = camera.width as usize;
    let pre_x: Vec<f64> = (0..w).map(|x| (x as f64 - camera.cx) / camera.fx).collect();
    let pre_y: Vec<f64> = (0..camera.height as usize)
        .map(|y| (y as f64 - camera.cy) / camera.fy)
        .collect();
    let delta = VSD_DELTA_M as f32;
    let mut union = 0usize;
    let mut inter = 0usize;
    let mut dists: Vec<f64> = Vec::new();
    for (i, (&ze, &zg)) in d_est.iter().zip(&d_gt).enumerate() {
        if ze <= 0.0 && zg <= 0.0 {
            continue;
        }
        let (px, py) = (pre_x[i % w], pre_y[i / w]);
        let dist = |d: f64| ((px * d) * (px * d) + (py * d) * (py * d) + d * d).sqrt();
        let dt = dist(depth.depth_m(i));
        let dg = dist(f64::from(zg));
        let de = dist(f64::from(ze));
        let visible = |dm: f64| (dm as f32 - dt as f32 <= delta || dt == 0.0) && dm > 0.0;
        let v_gt = visible(dg);
        let v_est = visible(de) || (v_gt && de > 0.0);
        if v_gt || v_est {
            union += 1;
        }
        if v_gt && v_est {
            inter += 1;
            dists.push((dg - de).abs() / diameter);
        }
    }
    if union == 0 {
        return Ok(vec![1.0; taus.len()]);
    }
    let comp = (union - inter) as f64;
    Ok(taus
        .iter()
        .map(|&tau| {
            let costs = dists.iter().filter(|&&d| d >= tau).count() as f64;
            (costs + comp) / union as f64
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::object::{symmetries_none, ObjectModel};

    /// A 10 cm square plate facing the camera (two triangles), 1 m in front of it.
    fn plate() -> ObjectModel {
        let h = 0.05;
        ObjectModel {
            points: vec![[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]],
            faces: vec![[0, 1, 2], [0, 2, 3]],
            diameter_m: 2.0 * h * 2f64.sqrt(),
            symmetries: symmetries_none(),
        }
    }

    fn camera() -> CameraSpec {
        CameraSpec {
            serial: "c".into(),
            fx: 200.0,
            fy: 200.0,
            cx: 79.5,
            cy: 59.5,
            width: 160,
            height: 120,
            t_world_camera: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        }
    }

    #[test]
    fn vsd_is_zero_at_the_truth_and_grows_with_depth_error() {
        let m = plate();
        let pm = PreparedModel::new(&m).unwrap();
        let cam = camera();
        let gt = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
        let observed = render_model_depth(&pm, &cam, &gt).unwrap();
        let covered = observed.iter().filter(|d| **d > 0.0).count();
        // 0.1 m at 1 m with f = 200 px: about 20 × 20 pixels.
        assert!((380..=450).contains(&covered), "{covered}");
        let img = DepthImage {
            width: 160,
            height: 120,
            data: DepthData::Metres(&observed),
        };
        let e = vsd_errors(&pm, &cam, &gt, &gt, &img).unwrap();
        assert_eq!(e, vec![0.0; 10]);
        // 1 cm behind: |ΔD| ≈ 0.01 m = 0.0707·diameter, so τ = 0.05 counts every pixel and
        // τ ≥ 0.1 none; the plate stays visible (a 1 cm step < δ).
        let est = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.01];
        let e = vsd_errors(&pm, &cam, &est, &gt, &img).unwrap();
        assert!(e[0] > 0.99, "{e:?}");
        assert!(e[1..].iter().all(|v| *v < 0.1), "{e:?}");
        // Far off to the side: the bounding spheres' projections do not overlap.
        let far = [0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 1.0];
        assert_eq!(
            vsd_errors(&pm, &cam, &far, &gt, &img).unwrap(),
            vec![1.0; 10]
        );
        // Millimetre input agrees with metres.
        let mm: Vec<u16> = observed
            .iter()
            .map(|d| (d * 1000.0).round() as u16)
            .collect();
        let img_mm = DepthImage {
            width: 160,
            height: 120,
            data: DepthData::Millimetres(&mm),
        };
        assert_eq!(
            vsd_errors(&pm, &cam, &gt, &gt, &img_mm).unwrap(),
            vec![0.0; 10]
        );
        // Wrong size is an error.
        let small = DepthImage {
            width: 10,
            height: 10,
            data: DepthData::Metres(&observed[..100]),
        };
        assert!(vsd_errors(&pm, &cam, &gt, &gt, &small).is_err());
    }

    #[test]
    fn an_occluded_truth_hides_the_occluded_part() {
        let m = plate();
        let pm = PreparedModel::new(&m).unwrap();
        let cam = camera();
        let gt = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
        let mut observed = render_model_depth(&pm, &cam, &gt).unwrap();
        // An occluder at 0.5 m over the left half of the image: there the plate is invisible
        // in both poses and does not count.
        for (i, d) in observed.iter_mut().enumerate() {
            if i % 160 < 80 {
                *d = 0.5;
            }
        }
        let img = DepthImage {
            width: 160,
            height: 120,
            data: DepthData::Metres(&observed),
        };
        // A 2 cm shift right: the right half's pixels overlap by most, the strip uncovered
        // by the estimate on the left edge of the visible part is the complement.
        let est = [0.0, 0.0, 0.0, 1.0, 0.02, 0.0, 1.0];
        let e = vsd_errors(&pm, &cam, &est, &gt, &img).unwrap();
        assert!(e[0] > 0.0 && e[0] < 1.0, "{e:?}");
        // With the occluder the union is the right half only, so the error differs from the
        // unoccluded one.
        let clean = render_model_depth(&pm, &cam, &gt).unwrap();
        let img2 = DepthImage {
            width: 160,
            height: 120,
            data: DepthData::Metres(&clean),
        };
        let e2 = vsd_errors(&pm, &cam, &est, &gt, &img2).unwrap();
        assert!((e[0] - e2[0]).abs() > 1e-3, "{e:?} {e2:?}");
    }
}
