#!/usr/bin/env python3
"""Independent reference for `dexrig eval` (the `dexrig-eval` crate): numpy only, no Rust.

Re-implements, from the upstream Python/Matlab sources, the object and hand pose metrics and
prints one JSON report. Usage:

    eval_reference.py [--series] INPUT.json    # report on stdout

With --series the output also has "series": {name: {"frame_slot": [..], "add_mm": [..],
"add_s_mm": [..], "mssd_mm": [.. | null], "mspd_px": [[per camera] ..], "vsd": [[per camera:
[per tau] | null] ..]}}: the per-frame errors (dexrig_eval::ObjectFrameErrors), for checks.

INPUT (what `dexrig_eval::EvalInput` serialises to; `dexrig eval --dump-input`). Units:
metres, world frame. A pose is [qx, qy, qz, qw, tx, ty, tz] = T_world_object (quaternion xyzw,
normalised here); a camera is a pinhole in the OpenCV optical frame (x right, y down,
z forward), pixel (u, v) = column u, row v, pixel centres at integer coordinates, and a world
point p is projected through T_world_camera^-1 * p.

    {
      "objects": [
        {"name": str,
         "points": [[x, y, z], ...],          # model vertices, object frame (m)
         "faces": [[i, j, k], ...],           # triangles (vertex indices), for VSD rendering
         "diameter_m": float,                 # max distance between two vertices (m)
         "symmetries": [{"R": [[3]x3], "t": [3]}, ...],   # object frame, t in m; identity
                                              # included; continuous ones already discretised
         "frames": [{"frame_slot": int, "est": [7], "gt": [7]}, ...]}
      ],
      "cameras": [{"serial": str, "fx", "fy", "cx", "cy": float (px),
                   "width", "height": int (px), "T_world_camera": [7]}, ...],
      "hand": {"frames": [{"frame_slot": int, "est": [[x, y, z] x 21], "gt": [[x, y, z] x 21]}]}
              | null,                          # keypoints in m, same order in est and gt
      "depth": {"images": [{"frame_slot": int, "serial": str, "path": str}, ...]} | null
    }

`depth.images[].path` is a .npy file (relative paths: relative to the JSON file's directory)
of shape (height, width), C order: dtype uint16 = depth in millimetres, float32 = metres; it is
the observed depth (z along the optical axis) of camera `serial` at `frame_slot`; 0, <= 0 or
non-finite = no measurement. Without `depth` (or for a (frame, camera) not listed) there is no
VSD for it; an object without any gets "vsd_recall": null and "bop_ar": null.

OUTPUT:

    {"objects": {name: {"add_mm", "add_s_mm", "auc_add", "auc_add_s", "recall_add_10pct",
                        "recall_add_s_10pct", "mssd_recall", "mspd_recall", "vsd_recall",
                        "bop_ar", "frames"}},
     "hand": {"mpjpe_mm", "pa_mpjpe_mm", "auc_50mm", "pa_auc_50mm", "per_keypoint_mm": [21],
              "frames"} | null}

Definitions (fractions in [0, 1]; each follows the named upstream code):
  ADD / ADD-S ....... bop_toolkit bop_toolkit_lib/pose_error.py add / adi (mean over vertices;
                      ADD-S: nearest estimated vertex to each true vertex); reported mean in mm
  auc_add(_s) ....... YCB-Video toolbox plot_accuracy_keyframe.m VOCap, 0..0.1 m (PoseCNN)
  recall_*_10pct .... fraction with error < 0.1 * diameter
  mssd_recall ....... pose_error.py mssd (min over symmetries of max vertex distance), gated
                      to inf unless |t_e - t_g| < diameter (scripts/eval_calc_errors.py);
                      mean over th in np.arange(0.05, 0.51, 0.05) of fraction(mssd/d < th)
  mspd_recall ....... pose_error.py mspd, misc.project_pts, per (frame, camera); mean over
                      th in np.arange(5, 51, 5) of fraction(mspd * 640 / width < th)
                      (scripts/eval_calc_scores.py normalized_by_im_width); a non-finite
                      projection distance counts as inf
  vsd_recall ........ pose_error.py vsd, step cost, visibility.py bop19 masks,
                      misc.depth_im_to_dist_im_fast, delta 15 mm, taus = np.arange(0.05,
                      0.51, 0.05) normalised by the diameter, gated by
                      misc.overlapping_sphere_projections (eval_calc_errors.py); mean over all
                      (tau, th in np.arange(0.05, 0.51, 0.05)) of fraction(e_tau < th) over the
                      (frame, camera) pairs with depth
  bop_ar ............ mean(vsd, mssd, mspd) (scripts/eval_bop19_pose.py; dex-ycb-toolkit
                      bop_eval.py)
  hand .............. dex-ycb-toolkit dex_ycb_toolkit/hpe_eval.py: keypoints * 1000 (mm),
                      FreiHAND utils/eval_util.py EvalUtil.get_measures(0, 50, 100) for the
                      absolute and the Procrustes-aligned (FreiHAND eval.py align_w_scale)
                      keypoints; per_keypoint_mm = absolute mean error of each keypoint

VSD renders depth with its own z-buffer, the rule of dexrig_fit::render::render_depth (which
the Rust side uses): vertices into the camera frame, u = fx*x/z + cx, v = fy*y/z + cy;
triangles with a vertex nearer than 0.05 m or |area| < 1e-12 px^2 skipped; pixel (x, y)
sampled at the integer coordinates inside the triangle's clamped bounding box; covered when all
three barycentric coordinates (l0, l1 from the edge functions times 1/area, l2 = 1 - l0 - l1)
are >= 0; the buffer holds float32(l0/za + l1/zb + l2/zc), the largest wins; depth =
float32(1) / buffer.
"""
import json
import math
import os
import sys

import numpy as np

NEAR_M = 0.05
VSD_DELTA_M = 0.015
YCB_MAX_M = 0.1


# --- geometry ----------------------------------------------------------------------------


def pose_rt(p):
    """[qx, qy, qz, qw, tx, ty, tz] -> (R 3x3, t 3): quaternion normalised, standard formula."""
    p = [float(v) for v in p]
    n = math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + p[3] * p[3])
    x, y, z, w = p[0] / n, p[1] / n, p[2] / n, p[3] / n
    R = np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )
    return R, np.array(p[4:7])


def transform_pts_Rt(pts, R, t):
    """bop_toolkit misc.transform_pts_Rt."""
    return (R.dot(pts.T) + t.reshape((3, 1))).T


def to_camera(cam, R, t):
    """T_camera_object = T_world_camera^-1 T_world_object."""
    Rc, tc = pose_rt(cam["T_world_camera"])
    return Rc.T.dot(R), Rc.T.dot(t - tc)


def cam_K(cam):
    return np.array([[cam["fx"], 0.0, cam["cx"]], [0.0, cam["fy"], cam["cy"]], [0.0, 0.0, 1.0]])


# --- per-pose errors (bop_toolkit pose_error.py) -------------------------------------------


def add(R_e, t_e, R_g, t_g, pts):
    pts_est = transform_pts_Rt(pts, R_e, t_e)
    pts_gt = transform_pts_Rt(pts, R_g, t_g)
    return np.linalg.norm(pts_est - pts_gt, axis=1).mean()


def adi(R_e, t_e, R_g, t_g, pts):
    """Nearest neighbours by brute force (bop_toolkit uses scipy's cKDTree: same values)."""
    pts_est = transform_pts_Rt(pts, R_e, t_e)
    pts_gt = transform_pts_Rt(pts, R_g, t_g)
    nn = np.empty(len(pts_gt))
    for s in range(0, len(pts_gt), 256):
        g = pts_gt[s : s + 256]
        d2 = ((g[:, None, :] - pts_est[None, :, :]) ** 2).sum(axis=2)
        nn[s : s + 256] = np.sqrt(d2.min(axis=1))
    return nn.mean()


def sym_poses(R_g, t_g, syms):
    """R_g S_R and R_g S_t + t_g for every symmetry (as pose_error.mssd / mspd)."""
    SR = np.array([s["R"] for s in syms], dtype=np.float64)
    St = np.array([s["t"] for s in syms], dtype=np.float64)
    return np.einsum("ij,sjk->sik", R_g, SR), St.dot(R_g.T) + t_g


def mssd(R_e, t_e, R_g, t_g, pts, syms):
    pts_est = transform_pts_Rt(pts, R_e, t_e)
    Rs, ts = sym_poses(R_g, t_g, syms)
    es = []
    for s in range(0, len(Rs), 64):
        pg = np.einsum("sij,nj->sni", Rs[s : s + 64], pts) + ts[s : s + 64, None, :]
        es.append(np.linalg.norm(pts_est[None] - pg, axis=2).max(axis=1))
    return float(np.concatenate(es).min())


def project_pts(pts, K, R, t):
    """bop_toolkit misc.project_pts."""
    P = K.dot(np.hstack((R, t.reshape(3, 1))))
    pts_h = np.hstack((pts, np.ones((pts.shape[0], 1))))
    pts_im = P.dot(pts_h.T)
    pts_im /= pts_im[2, :]
    return pts_im[:2, :].T


def mspd(R_e, t_e, R_g, t_g, K, pts, syms):
    """pose_error.mspd, the symmetries projected together (project_pts' arithmetic, batched);
    a non-finite distance counts as inf."""
    with np.errstate(divide="ignore", invalid="ignore"):
        proj_est = project_pts(pts, K, R_e, t_e)
        Rs, ts = sym_poses(R_g, t_g, syms)
        pts_h = np.hstack((pts, np.ones((pts.shape[0], 1))))
        es = []
        for s in range(0, len(Rs), 64):
            P = np.einsum("ij,sjk->sik", K, np.concatenate((Rs[s : s + 64], ts[s : s + 64, :, None]), axis=2))
            pts_im = np.einsum("sij,nj->sin", P, pts_h)
            pts_im /= pts_im[:, 2:3, :]
            proj = np.transpose(pts_im[:, :2, :], (0, 2, 1))
            d = np.linalg.norm(proj_est[None] - proj, axis=2)
            d = np.where(np.isfinite(d), d, np.inf)
            es.append(d.max(axis=1))
    return float(np.concatenate(es).min())


# --- VSD ----------------------------------------------------------------------------------


def render_depth(pts, faces, cam, R_c, t_c):
    """Depth (float32 m, 0 = none) of the mesh at camera-frame pose (R_c, t_c); see the module
    docstring for the rule (that of dexrig_fit::render::render_depth). Vectorised over every
    (triangle, bounding-box pixel) pair; the z-buffer is a float32 maximum of 1/z, which does
    not depend on the order."""
    w, h = int(cam["width"]), int(cam["height"])
    fx, fy, cx, cy = float(cam["fx"]), float(cam["fy"]), float(cam["cx"]), float(cam["cy"])
    pc = transform_pts_Rt(pts, R_c, t_c)
    U = fx * pc[:, 0] / pc[:, 2] + cx
    V = fy * pc[:, 1] / pc[:, 2] + cy
    Z = pc[:, 2]
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    a0, a1, az = U[F[:, 0]], V[F[:, 0]], Z[F[:, 0]]
    b0, b1, bz = U[F[:, 1]], V[F[:, 1]], Z[F[:, 1]]
    c0, c1, cz = U[F[:, 2]], V[F[:, 2]], Z[F[:, 2]]
    with np.errstate(divide="ignore", invalid="ignore"):
        area = (b0 - a0) * (c1 - a1) - (b1 - a1) * (c0 - a0)
        ok = (az >= NEAR_M) & (bz >= NEAR_M) & (cz >= NEAR_M) & (np.abs(area) >= 1e-12)
        x0 = np.maximum(np.ceil(np.minimum(np.minimum(a0, b0), c0)), 0.0)
        x1 = np.minimum(np.floor(np.maximum(np.maximum(a0, b0), c0)), float(w - 1))
        y0 = np.maximum(np.ceil(np.minimum(np.minimum(a1, b1), c1)), 0.0)
        y1 = np.minimum(np.floor(np.maximum(np.maximum(a1, b1), c1)), float(h - 1))
        ok &= (x0 <= x1) & (y0 <= y1)
    buf = np.zeros(h * w, dtype=np.float32)
    if ok.any():
        sel = np.nonzero(ok)[0]
        x0i, y0i = x0[sel].astype(np.int64), y0[sel].astype(np.int64)
        bw = x1[sel].astype(np.int64) - x0i + 1
        bh = y1[sel].astype(np.int64) - y0i + 1
        n = bw * bh
        tri = np.repeat(np.arange(len(sel)), n)
        k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        xi = x0i[tri] + k % bw[tri]
        yi = y0i[tri] + k // bw[tri]
        px, py = xi.astype(np.float64), yi.astype(np.float64)
        f = sel[tri]
        A0, A1, B0, B1, C0, C1 = a0[f], a1[f], b0[f], b1[f], c0[f], c1[f]
        inv_area = 1.0 / area[f]
        l0 = ((B0 - px) * (C1 - py) - (B1 - py) * (C0 - px)) * inv_area
        l1 = ((C0 - px) * (A1 - py) - (C1 - py) * (A0 - px)) * inv_area
        l2 = 1.0 - l0 - l1
        inside = (l0 >= 0.0) & (l1 >= 0.0) & (l2 >= 0.0)
        iz = (l0 * (1.0 / az[f]) + l1 * (1.0 / bz[f]) + l2 * (1.0 / cz[f])).astype(np.float32)
        np.maximum.at(buf, (yi * w + xi)[inside], iz[inside])
    buf = buf.reshape(h, w)
    out = np.zeros_like(buf)
    hit = buf > 0
    out[hit] = np.float32(1.0) / buf[hit]
    return out


_PRE = {}


def depth_im_to_dist_im_fast(depth_im, K):
    """bop_toolkit misc.depth_im_to_dist_im_fast (its Precomputer cache too)."""
    key = (depth_im.shape, tuple(K.ravel()))
    if key not in _PRE:
        xs, ys = np.meshgrid(np.arange(depth_im.shape[1]), np.arange(depth_im.shape[0]))
        _PRE[key] = ((xs - K[0, 2]) / np.float64(K[0, 0]), (ys - K[1, 2]) / np.float64(K[1, 1]))
    pre_Xs, pre_Ys = _PRE[key]
    return np.sqrt(
        np.multiply(pre_Xs, depth_im) ** 2
        + np.multiply(pre_Ys, depth_im) ** 2
        + depth_im.astype(np.float64) ** 2
    )


def estimate_visib_mask(d_test, d_model, delta):
    """bop_toolkit visibility._estimate_visib_mask, visib_mode='bop19'."""
    d_diff = d_model.astype(np.float32) - d_test.astype(np.float32)
    return np.logical_and(np.logical_or(d_diff <= np.float32(delta), d_test == 0), d_model > 0)


def overlapping_sphere_projections(radius, p1, p2):
    """bop_toolkit misc.overlapping_sphere_projections."""
    if p1[2] == 0 or p2[2] == 0:
        return False
    proj1 = (p1 / p1[2])[:2]
    proj2 = (p2 / p2[2])[:2]
    proj_dist = np.linalg.norm(proj1 - proj2)
    proj_dist_thresh = radius * (1.0 / p1[2] + 1.0 / p2[2])
    return proj_dist < proj_dist_thresh


def vsd(R_e, t_e, R_g, t_g, depth_test, cam, taus, diameter, pts, faces):
    """bop_toolkit pose_error.vsd (step cost, normalised by the diameter), camera-frame poses,
    with eval_calc_errors.py's sphere-projection gate."""
    if not overlapping_sphere_projections(0.5 * diameter, t_e, t_g):
        return [1.0] * len(taus)
    K = cam_K(cam)
    depth_est = render_depth(pts, faces, cam, R_e, t_e)
    depth_gt = render_depth(pts, faces, cam, R_g, t_g)
    dist_test = depth_im_to_dist_im_fast(depth_test, K)
    dist_gt = depth_im_to_dist_im_fast(depth_gt, K)
    dist_est = depth_im_to_dist_im_fast(depth_est, K)
    visib_gt = estimate_visib_mask(dist_test, dist_gt, VSD_DELTA_M)
    visib_est = estimate_visib_mask(dist_test, dist_est, VSD_DELTA_M)
    visib_est = np.logical_or(visib_est, np.logical_and(visib_gt, dist_est > 0))
    visib_inter = np.logical_and(visib_gt, visib_est)
    visib_union = np.logical_or(visib_gt, visib_est)
    union = visib_union.sum()
    comp = union - visib_inter.sum()
    dists = np.abs(dist_gt[visib_inter] - dist_est[visib_inter]) / diameter
    if union == 0:
        return [1.0] * len(taus)
    return [(np.sum(dists >= tau) + comp) / float(union) for tau in taus]


def load_depth(path):
    d = np.load(path)
    if d.dtype == np.uint16:
        d = d.astype(np.float64) / 1000.0
    elif d.dtype == np.float32:
        d = d.astype(np.float64)
    else:
        raise ValueError("depth %s: dtype %s (want uint16 mm or float32 m)" % (path, d.dtype))
    return np.where(np.isfinite(d) & (d > 0), d, 0.0)


# --- aggregation ---------------------------------------------------------------------------


def vocap_auc(errors_m):
    """YCB-Video toolbox plot_accuracy_keyframe.m: D(D > 0.1) = inf; sort; VOCap."""
    n = len(errors_m)
    if n == 0:
        return 0.0
    D = np.array(errors_m, dtype=np.float64)
    D[np.isnan(D) | (D > YCB_MAX_M)] = np.inf
    d = np.sort(D)
    accuracy = np.cumsum(np.ones(n)) / n
    keep = np.isfinite(d)
    rec, prec = d[keep], accuracy[keep]
    if len(rec) == 0:
        return 0.0
    mrec = np.concatenate(([0.0], rec, [YCB_MAX_M]))
    mpre = np.concatenate(([0.0], prec, [prec[-1]]))
    for i in range(1, len(mpre)):
        mpre[i] = max(mpre[i], mpre[i - 1])
    i = np.nonzero(mrec[1:] != mrec[:-1])[0] + 1
    return float(np.sum((mrec[i] - mrec[i - 1]) * mpre[i]) * 10)


def recall(errors, th):
    """score.calc_recall with one target per entry and pose_matching's e < th."""
    if len(errors) == 0:
        return 0.0
    return float(np.mean(np.asarray(errors, dtype=np.float64) < th))


def fnum(v):
    v = float(v)
    return v if math.isfinite(v) else None


def fnum_or_none(v):
    return None if v is None else fnum(v)


def evaluate_object(obj, cams, depth_of):
    pts = np.array(obj["points"], dtype=np.float64)
    faces = obj["faces"]
    syms = obj["symmetries"]
    d = float(obj["diameter_m"])
    taus = np.arange(0.05, 0.51, 0.05)
    ths01 = np.arange(0.05, 0.51, 0.05)
    ths_px = np.arange(5, 51, 5)
    add_e, adi_e, mssd_norm, mspd_norm = [], [], [], []
    vsd_e = []  # one list of per-tau errors per (frame, camera) with depth
    series = {"frame_slot": [], "add_mm": [], "add_s_mm": [], "mssd_mm": [], "mspd_px": [], "vsd": []}
    for f in obj["frames"]:
        R_e, t_e = pose_rt(f["est"])
        R_g, t_g = pose_rt(f["gt"])
        add_e.append(add(R_e, t_e, R_g, t_g, pts))
        adi_e.append(adi(R_e, t_e, R_g, t_g, pts))
        if np.linalg.norm(t_e - t_g) < d:
            e_mssd = mssd(R_e, t_e, R_g, t_g, pts, syms)
        else:
            e_mssd = np.inf
        mssd_norm.append(e_mssd / d)
        series["frame_slot"].append(f["frame_slot"])
        series["add_mm"].append(float(add_e[-1]) * 1000.0)
        series["add_s_mm"].append(float(adi_e[-1]) * 1000.0)
        series["mssd_mm"].append(fnum(e_mssd * 1000.0))
        series["mspd_px"].append([])
        series["vsd"].append([])
        for cam in cams:
            Rce, tce = to_camera(cam, R_e, t_e)
            Rcg, tcg = to_camera(cam, R_g, t_g)
            e = mspd(Rce, tce, Rcg, tcg, cam_K(cam), pts, syms)
            mspd_norm.append(640.0 / float(cam["width"]) * e)
            series["mspd_px"][-1].append(fnum(e))
            depth = depth_of(f["frame_slot"], cam["serial"])
            if depth is not None:
                if depth.shape != (int(cam["height"]), int(cam["width"])):
                    raise ValueError("depth of %s has shape %s" % (cam["serial"], depth.shape))
                vsd_e.append(vsd(Rce, tce, Rcg, tcg, depth, cam, taus, d, pts, faces))
                series["vsd"][-1].append([float(v) for v in vsd_e[-1]])
            else:
                series["vsd"][-1].append(None)
    mssd_recall = float(np.mean([recall(mssd_norm, th) for th in ths01]))
    mspd_recall = float(np.mean([recall(mspd_norm, th) for th in ths_px]))
    if vsd_e:
        per_tau = np.array(vsd_e).T
        vsd_recall = float(np.mean([recall(per_tau[k], th) for k in range(len(taus)) for th in ths01]))
        bop_ar = float(np.mean([vsd_recall, mssd_recall, mspd_recall]))
    else:
        vsd_recall, bop_ar = None, None
    n = len(obj["frames"])
    return series, {
        "add_mm": fnum(np.mean(np.array(add_e) * 1000.0)) if n else None,
        "add_s_mm": fnum(np.mean(np.array(adi_e) * 1000.0)) if n else None,
        "auc_add": vocap_auc(add_e),
        "auc_add_s": vocap_auc(adi_e),
        "recall_add_10pct": recall(add_e, 0.1 * d),
        "recall_add_s_10pct": recall(adi_e, 0.1 * d),
        "mssd_recall": mssd_recall,
        "mspd_recall": mspd_recall,
        "vsd_recall": vsd_recall,
        "bop_ar": bop_ar,
        "frames": n,
    }


# --- hand (dex-ycb-toolkit hpe_eval.py, FreiHAND eval.py / utils/eval_util.py) --------------


def trapz(y, x):
    f = getattr(np, "trapezoid", None) or np.trapz
    return f(y, x)


class EvalUtil:
    def __init__(self, num_kp=21):
        self.data = [[] for _ in range(num_kp)]
        self.num_kp = num_kp

    def feed(self, keypoint_gt, keypoint_vis, keypoint_pred):
        diff = keypoint_gt - keypoint_pred
        euclidean_dist = np.sqrt(np.sum(np.square(diff), axis=1))
        for i in range(keypoint_gt.shape[0]):
            if keypoint_vis[i]:
                self.data[i].append(euclidean_dist[i])

    def _get_pck(self, kp_id, threshold):
        if len(self.data[kp_id]) == 0:
            return None
        data = np.array(self.data[kp_id])
        return np.mean((data <= threshold).astype("float"))

    def _get_epe(self, kp_id):
        if len(self.data[kp_id]) == 0:
            return None, None
        data = np.array(self.data[kp_id])
        return np.mean(data), np.median(data)

    def get_measures(self, val_min, val_max, steps):
        thresholds = np.array(np.linspace(val_min, val_max, steps))
        norm_factor = trapz(np.ones_like(thresholds), thresholds)
        epe_mean_all, auc_all, pck_curve_all, per_kp = [], [], [], []
        for part_id in range(self.num_kp):
            mean, _median = self._get_epe(part_id)
            per_kp.append(mean)
            if mean is None:
                continue
            epe_mean_all.append(mean)
            pck_curve = np.array([self._get_pck(part_id, t) for t in thresholds])
            pck_curve_all.append(pck_curve)
            auc_all.append(trapz(pck_curve, thresholds) / norm_factor)
        if not epe_mean_all:
            return None, None, per_kp
        return float(np.mean(epe_mean_all)), float(np.mean(auc_all)), per_kp


def align_w_scale(mtx1, mtx2):
    """FreiHAND eval.py align_w_scale, with scipy.linalg.orthogonal_procrustes written out:
    u, w, vt = svd((B.T A).T); R = u vt; scale = w.sum()."""
    t1 = mtx1.mean(0)
    t2 = mtx2.mean(0)
    mtx1_t = mtx1 - t1
    mtx2_t = mtx2 - t2
    s1 = np.linalg.norm(mtx1_t) + 1e-8
    mtx1_t /= s1
    s2 = np.linalg.norm(mtx2_t) + 1e-8
    mtx2_t /= s2
    u, w, vt = np.linalg.svd(mtx2_t.T.dot(mtx1_t).T)
    R = u.dot(vt)
    s = w.sum()
    mtx2_t = np.dot(mtx2_t, R.T) * s
    return mtx2_t * s1 + t1


def evaluate_hand(hand):
    frames = hand["frames"]
    num_kp = len(frames[0]["gt"]) if frames else 21
    ab, pa = EvalUtil(num_kp), EvalUtil(num_kp)
    for f in frames:
        kpt_gt = np.array(f["gt"], dtype=np.float64) * 1000
        kpt_pred = np.array(f["est"], dtype=np.float64) * 1000
        vis = np.ones_like(kpt_gt[:, 0])
        ab.feed(kpt_gt, vis, kpt_pred)
        pa.feed(kpt_gt, vis, align_w_scale(kpt_gt, kpt_pred))
    mean_ab, auc_ab, per_kp = ab.get_measures(0.0, 50.0, 100)
    mean_pa, auc_pa, _ = pa.get_measures(0.0, 50.0, 100)
    return {
        "mpjpe_mm": fnum_or_none(mean_ab),
        "pa_mpjpe_mm": fnum_or_none(mean_pa),
        "auc_50mm": fnum_or_none(auc_ab),
        "pa_auc_50mm": fnum_or_none(auc_pa),
        "per_keypoint_mm": [fnum_or_none(v) for v in per_kp],
        "frames": len(frames),
    }


def main(argv):
    args = argv[1:]
    with_series = "--series" in args
    args = [a for a in args if a != "--series"]
    if len(args) != 1:
        sys.stderr.write("usage: eval_reference.py [--series] INPUT.json\n")
        return 2
    path = args[0]
    with open(path) as f:
        inp = json.load(f)
    base = os.path.dirname(os.path.abspath(path))
    images = {}
    if inp.get("depth"):
        for ref in inp["depth"]["images"]:
            p = ref["path"]
            images[(int(ref["frame_slot"]), ref["serial"])] = p if os.path.isabs(p) else os.path.join(base, p)
    cache = {}

    def depth_of(frame_slot, serial):
        key = (int(frame_slot), serial)
        if key not in images:
            return None
        if key not in cache:
            cache.clear()  # frames are visited in order per object; keep memory bounded
            cache[key] = load_depth(images[key])
        return cache[key]

    out = {"objects": {}, "hand": None}
    all_series = {}
    for obj in inp["objects"]:
        all_series[obj["name"]], out["objects"][obj["name"]] = evaluate_object(obj, inp["cameras"], depth_of)
    if with_series:
        out["series"] = all_series
    if inp.get("hand"):
        out["hand"] = evaluate_hand(inp["hand"])
    json.dump(out, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
