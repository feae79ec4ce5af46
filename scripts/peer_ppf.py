#!/usr/bin/env python3
"""Peer for `dexrig detect`: OpenCV contrib's PPF3DDetector (Drost et al. 2010) on one BOP depth frame.

Modes:
  peer (default)     train PPF3DDetector per model, match on the scene cloud built from the depth PNG,
                     optionally ICP the top results, score the top-voted pose per object by ADD-S.
  --score-csv FILE   score a BOP results CSV (e.g. `dexrig detect --out`) with the same ADD-S scorer,
                     so dexrig and the peer are scored identically.

Both print one JSON object on stdout. ADD-S (mm): mean over the model's vertices (posed by the estimate)
of the distance to the nearest vertex of the GT-posed model; found: ADD-S < 10 % of the model diameter
(max distance between two vertices).

Timing scope (matches dexrig detect's `image_s`): from the decoded depth image to the last pose, models
trained beforehand and not counted (train_s is reported apart, per model).

Needs numpy and opencv-contrib-python-headless (scipy optional: cKDTree, else numpy chunks).
"""
import argparse
import csv
import json
import os
import sys
import time
from fractions import Fraction

import numpy as np

# YCB-Video obj_id -> YCB mesh name in ../shared/data/ycb
YCB_NAMES = {
    1: "002_master_chef_can", 2: "003_cracker_box", 3: "004_sugar_box", 4: "005_tomato_soup_can",
    5: "006_mustard_bottle", 6: "007_tuna_fish_can", 7: "008_pudding_box", 8: "009_gelatin_box",
    9: "010_potted_meat_can", 10: "011_banana", 11: "019_pitcher_base", 12: "021_bleach_cleanser",
    13: "024_bowl", 14: "025_mug", 15: "035_power_drill", 16: "036_wood_block", 17: "037_scissors",
    18: "040_large_marker", 19: "051_large_clamp", 20: "052_extra_large_clamp", 21: "061_foam_brick",
}


def load_obj(path):
    """Vertices (N,3) and triangles (M,3, 0-based) of an OBJ (only v / f lines)."""
    vs, fs = [], []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                vs.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx = [int(p.split("/")[0]) for p in line.split()[1:]]
                for k in range(1, len(idx) - 1):  # fan-triangulate polygons
                    fs.append([idx[0], idx[k], idx[k + 1]])
    v = np.asarray(vs, dtype=np.float64)
    fa = np.asarray(fs, dtype=np.int64)
    fa = np.where(fa < 0, fa + len(v) + 1, fa) - 1
    return v, fa


def vertex_normals(v, f):
    """Area-weighted vertex normals, oriented outwards (flipped as a whole if the winding is inward)."""
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length = 2 × area
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.maximum(norm, 1e-12)
    if np.sum(np.einsum("ij,ij->i", n, v - v.mean(axis=0))) < 0:
        n = -n
    return n


def diameter(v):
    try:
        from scipy.spatial import ConvexHull

        h = v[ConvexHull(v).vertices]
    except Exception:
        h = v
    best = 0.0
    for i in range(0, len(h), 512):
        d = np.linalg.norm(h[i:i + 512, None, :] - h[None, :, :], axis=2)
        best = max(best, float(d.max()))
    return best


def nn_dist(query, ref):
    try:
        from scipy.spatial import cKDTree

        return cKDTree(ref).query(query, k=1)[0]
    except ImportError:
        out = np.empty(len(query))
        r2 = np.sum(ref * ref, axis=1)
        for i in range(0, len(query), 1024):
            q = query[i:i + 1024]
            d2 = np.sum(q * q, axis=1)[:, None] - 2.0 * q @ ref.T + r2[None, :]
            out[i:i + 1024] = np.sqrt(np.maximum(d2.min(axis=1), 0.0))
        return out


def add_s_mm(v_mm, r_est, t_est_mm, r_gt, t_gt_mm):
    est = v_mm @ np.asarray(r_est).T + np.asarray(t_est_mm)
    gt = v_mm @ np.asarray(r_gt).T + np.asarray(t_gt_mm)
    return float(nn_dist(est, gt).mean())


def load_scene(scene_dir):
    with open(os.path.join(scene_dir, "scene_camera.json")) as f:
        cams = json.load(f)
    with open(os.path.join(scene_dir, "scene_gt.json")) as f:
        gts = json.load(f)
    return cams, gts


class Models:
    def __init__(self, models_dir, units):
        self.dir, self.scale_to_m = models_dir, (1.0 if units == "m" else 0.001)
        self.cache = {}

    def get(self, obj_id):
        if obj_id not in self.cache:
            cands = [os.path.join(self.dir, f"obj_{obj_id:06d}.obj")]
            if obj_id in YCB_NAMES:
                cands.append(os.path.join(self.dir, YCB_NAMES[obj_id] + ".obj"))
            path = next((p for p in cands if os.path.exists(p)), None)
            if path is None:
                raise FileNotFoundError(f"no mesh for obj_id {obj_id} in {self.dir} (tried {cands})")
            v, f = load_obj(path)
            v = v * self.scale_to_m
            self.cache[obj_id] = dict(path=path, v_m=v, f=f, n=vertex_normals(v, f),
                                      diameter_mm=diameter(v) * 1000.0)
        return self.cache[obj_id]


def score_rows(models, gts, rows):
    """rows: {(im_id, obj_id): (R 3x3, t mm) or None} -> per object {add_s_mm, found, ...}."""
    out = {}
    for im_key, objs in gts.items():
        for g in objs:
            oid = int(g["obj_id"])
            m = models.get(oid)
            r_gt = np.asarray(g["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
            t_gt = np.asarray(g["cam_t_m2c"], dtype=np.float64)
            est = rows.get((int(im_key), oid))
            name = g.get("obj_name", YCB_NAMES.get(oid, str(oid)))
            rec = dict(im_id=int(im_key), obj_id=oid, obj_name=name,
                       diameter_mm=round(m["diameter_mm"], 2))
            if est is None:
                rec.update(add_s_mm=None, found=False)
            else:
                a = add_s_mm(m["v_m"] * 1000.0, est[0], est[1], r_gt, t_gt)
                rec.update(add_s_mm=round(a, 3), found=bool(a < 0.1 * m["diameter_mm"]))
            out[f"{im_key}:{oid}" if len(gts) > 1 else str(oid)] = rec
    return out


def mode_score_csv(args):
    cams, gts = load_scene(args.scene_dir)
    models = Models(args.models, args.model_units)
    best, times = {}, {}
    with open(args.score_csv) as f:
        for r in csv.DictReader(f):
            key = (int(r["im_id"]), int(r["obj_id"]))
            s = float(r["score"])
            if key not in best or s > best[key][0]:
                rm = np.array([float(x) for x in r["R"].split()]).reshape(3, 3)
                tm = np.array([float(x) for x in r["t"].split()])
                best[key] = (s, rm, tm)
            times[int(r["im_id"])] = float(r["time"])
    per = score_rows(models, gts, {k: (v[1], v[2]) for k, v in best.items()})
    for rec in per.values():
        sc = best.get((rec["im_id"], rec["obj_id"]))
        rec["score"] = None if sc is None else sc[0]
    print(json.dumps(dict(mode="score-csv", csv=args.score_csv, objects=per,
                          image_s={str(k): v for k, v in times.items()})))


def backproject(depth_u16, cam):
    k = np.asarray(cam["cam_K"], dtype=np.float64).reshape(3, 3)
    z = depth_u16.astype(np.float32) * np.float32(cam["depth_scale"] / 1000.0)  # metres
    h, w = z.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    ok = z > 0
    z = z[ok]
    x = (u[ok] - k[0, 2]) * z / k[0, 0]
    y = (v[ok] - k[1, 2]) * z / k[1, 1]
    return np.stack([x, y, z], axis=1).astype(np.float32)


def voxel_average(pcn, voxel_m):
    """Isotropic voxel grid: mean point and mean (renormalised) normal per occupied voxel.

    OpenCV's match() quantizes the scene by relativeSceneDistance × the *scene's* bounding box,
    per axis; on a full depth frame (0.7–3.7 m deep) that is a cell of ~15 cm along z.
    """
    keys = np.floor(pcn[:, :3] / voxel_m).astype(np.int64)
    _, inv, cnt = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    out = np.zeros((len(cnt), 6), dtype=np.float64)
    for k in range(6):
        out[:, k] = np.bincount(inv, weights=pcn[:, k], minlength=len(cnt))
    out[:, :3] /= cnt[:, None]
    out[:, 3:] /= np.maximum(np.linalg.norm(out[:, 3:], axis=1, keepdims=True), 1e-12)
    return out.astype(np.float32)


def mode_peer(args):
    import cv2

    if args.threads:
        cv2.setNumThreads(args.threads)
    ppf = cv2.ppf_match_3d
    cams, gts = load_scene(args.scene_dir)
    models = Models(args.models, args.model_units)
    im_keys = sorted(gts, key=int)
    obj_ids = sorted({int(g["obj_id"]) for k in im_keys for g in gts[k]})

    # Training: once per model, timed apart (not part of an image's time).
    detectors, train_s = {}, {}
    for oid in obj_ids:
        m = models.get(oid)
        pc = np.hstack([m["v_m"], m["n"]]).astype(np.float32)
        t0 = time.perf_counter()
        det = ppf.PPF3DDetector(args.rel_sampling, args.rel_distance, args.num_angles)
        det.trainModel(pc)
        train_s[oid] = time.perf_counter() - t0
        detectors[oid] = (det, pc)

    results = {}
    for im_key in im_keys:
        cam = cams[im_key]
        depth = cv2.imread(os.path.join(args.scene_dir, "depth", f"{int(im_key):06d}.png"),
                           cv2.IMREAD_UNCHANGED)
        if depth is None or depth.dtype != np.uint16:
            sys.exit(f"peer_ppf: cannot read 16-bit depth for image {im_key}")
        per_scene_step = {}
        for step in args.scene_steps:
            t0 = time.perf_counter()
            xyz = backproject(depth, cam)
            if args.pixel_stride > 1:  # not by default
                xyz = xyz[:: args.pixel_stride]
            _, scene = ppf.computeNormalsPC3d(xyz, args.normal_neighbors, True, (0.0, 0.0, 0.0))
            scene = scene.astype(np.float32)
            if args.scene_voxel_mm > 0:
                scene = voxel_average(scene, args.scene_voxel_mm / 1000.0)
            scene_s = time.perf_counter() - t0
            icp = ppf.ICP(args.icp_iterations, 0.005, 2.5, 8) if args.icp_top > 0 else None
            ests, objs = {}, {}
            for oid in obj_ids:
                det, pc = detectors[oid]
                t0 = time.perf_counter()
                poses = det.match(scene, step, args.rel_scene_distance)
                match_s = time.perf_counter() - t0
                poses = sorted(poses, key=lambda p: -p.numVotes)
                icp_s, raw = 0.0, None
                if poses:
                    raw = np.array(poses[0].pose, dtype=np.float64)
                    top = poses[: args.icp_top] if icp is not None else []
                    if top:
                        t0 = time.perf_counter()
                        _, top = icp.registerModelToScene(pc, scene, top)
                        icp_s = time.perf_counter() - t0
                        # still the top-voted hypothesis, now refined (ICP keeps the votes)
                        pose = np.array(poses[0].pose if not top else top[0].pose, dtype=np.float64)
                    else:
                        pose = raw
                    ests[(int(im_key), oid)] = (pose[:3, :3], pose[:3, 3] * 1000.0)
                objs[oid] = dict(match_s=match_s, icp_s=icp_s, train_s=train_s[oid],
                                 n_poses=len(poses),
                                 top_votes=int(poses[0].numVotes) if poses else 0,
                                 raw=raw)
            scored = score_rows(models, {im_key: gts[im_key]}, ests)
            raw_scored = score_rows(models, {im_key: gts[im_key]},
                                    {(int(im_key), o): (d["raw"][:3, :3], d["raw"][:3, 3] * 1000.0)
                                     for o, d in objs.items() if d["raw"] is not None})
            per = {}
            for oid, d in objs.items():
                rec = scored[str(oid)]
                rec.update(match_s=round(d["match_s"], 4), icp_s=round(d["icp_s"], 4),
                           train_s=round(d["train_s"], 4), n_poses=d["n_poses"],
                           top_votes=d["top_votes"],
                           add_s_mm_no_icp=raw_scored[str(oid)]["add_s_mm"],
                           found_no_icp=raw_scored[str(oid)]["found"])
                per[str(oid)] = rec
            total_match = sum(d["match_s"] for d in objs.values())
            total_icp = sum(d["icp_s"] for d in objs.values())
            per_scene_step[f"{step:g}"] = dict(
                scene_points=int(len(scene)), scene_s=round(scene_s, 4),
                match_s_total=round(total_match, 4), icp_s_total=round(total_icp, 4),
                image_s=round(scene_s + total_match + total_icp, 4), objects=per)
        results[im_key] = per_scene_step
    print(json.dumps(dict(
        mode="peer", cv2_version=cv2.__version__, threads=cv2.getNumThreads(),
        params=dict(rel_sampling=args.rel_sampling, rel_distance=args.rel_distance,
                    num_angles=args.num_angles, scene_steps=args.scene_steps,
                    rel_scene_distance=args.rel_scene_distance, icp_top=args.icp_top,
                    icp_iterations=args.icp_iterations, normal_neighbors=args.normal_neighbors, scene_voxel_mm=args.scene_voxel_mm,
                    pixel_stride=args.pixel_stride),
        train_s={str(k): round(v, 4) for k, v in train_s.items()},
        images=results)))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene-dir", required=True)
    p.add_argument("--models", required=True)
    p.add_argument("--model-units", choices=["m", "mm"], default="m")
    p.add_argument("--score-csv", help="score this BOP results CSV instead of running the peer")
    p.add_argument("--rel-sampling", type=float, default=0.05)
    p.add_argument("--rel-distance", type=float, default=0.05)
    p.add_argument("--num-angles", type=int, default=30)
    p.add_argument("--scene-steps", type=lambda s: [float(Fraction(x)) for x in s.split(",")], default=[1.0 / 8],
                   help="relativeSceneSampleStep values, comma-separated (e.g. 1/8,1/5)")
    p.add_argument("--rel-scene-distance", type=float, default=0.05)
    p.add_argument("--icp-top", type=int, default=5, help="ICP the top N poses (0: no ICP)")
    p.add_argument("--icp-iterations", type=int, default=100)
    p.add_argument("--normal-neighbors", type=int, default=10)
    p.add_argument("--scene-voxel-mm", type=float, default=0.0,
                   help="voxel-average the scene cloud (after normals) at this size, mm; 0: off (default)")
    p.add_argument("--pixel-stride", type=int, default=1)
    p.add_argument("--threads", type=int, default=0, help="cv2.setNumThreads (0: OpenCV's default)")
    args = p.parse_args()
    if args.score_csv:
        mode_score_csv(args)
    else:
        mode_peer(args)


if __name__ == "__main__":
    main()
