#!/usr/bin/env python3
"""Independent `dexrig eval --json` on dexrig MCAP recordings (numpy + the Python `mcap`
packages, no Rust). Usage:

    eval_recording.py FIT.mcap [--truth RAW.mcap] [--series] [--jobs N] [--reference-adi]
                                                                  # report on stdout

Reads the recording itself and hands the metrics to the reference of this folder
(eval_reference.py: evaluate_object / evaluate_hand, the input dict its docstring defines):

  sets ....... the /fit/poses messages of FIT (JSON), in file order
  truth ...... the /truth/poses messages (JSON) of RAW (--truth) or else of FIT, by frame_slot;
               the last message of a slot wins
  objects .... the MCAP metadata record `dexrig.config` of FIT: its `toml` ([[object]] name,
               mesh (relative paths against `base_dir`), units m | mm | cm) and the OBJ files,
               read here: points = every `v` line * scale in file order, faces = every `f` line
               fan-triangulated (first number of each vertex reference, 1-based; negative =
               relative to the vertices read so far), diameter = exact max vertex distance,
               symmetries = the identity, or with --models-info (a BOP models_info.json,
               keyed by the objects' ycb_id; t and offsets in mm) bop_toolkit's
               get_symmetry_transformations of the object's entry (max_sym_disc_step 0.01)
  cameras .... FIT's /cam/<serial>/calibration (foxglove.CameraCalibration, the first per
               serial: fx K[0], fy K[4], cx K[2], cy K[5], width, height) and the first /tf
               transform world -> cam/<serial> (foxglove.FrameTransforms); sorted by serial
  depth ...... FIT's /cam/<serial>/depth (foxglove.RawImage 16UC1, little-endian u16 mm); an image
               belongs to the set whose capture_unix_ns == timestamp.sec * 10^9 + nsec
  pairing .... object k of a set <-> truth objects[k]; evaluated iff the slot has truth, truth
               objects[k] exists and is not [0,0,0,1,0,0,0], and the estimate pose_xyzw_t is not
               null ("missed": truth there but estimate null). Hand: evaluated iff the truth
               keypoints (21) are not all zeros and the set's hand has 21 keypoints ("missed":
               truth there, hand null)

OUTPUT (one JSON object): {"recording": FIT, "truth": RAW or FIT, "sets": n,
  "objects": {name: {<eval_reference ObjectReport keys>, "missed": n}},
  "hand": {<eval_reference HandReport keys>, "missed": n} | null (no hand frame evaluated)}
  and with --series the reference's "series".

Depth memory: FIT is read twice. The first pass decodes everything but the depth images; the
second reads only the depth topics and keeps, for the (frame set, camera) pairs of the sets
with an evaluated object frame, the image's bytes zlib-compressed (level 1); depth_of
decompresses one image per call (as eval_reference.main's load_depth: float64 m, 0 = none).
A file without a readable summary (its writer was killed) is read linearly as far as it goes.

Speed, same numbers: eval_reference.adi (ADD-S) compares every vertex pair; it is replaced here
by adi_pruned, which computes the same pairs' distances the same way but skips the leaves of
vertices that cannot be nearest (the same floats: checked equal to the bit on a 3-object
recording, good and wrong poses); --reference-adi uses the reference's. The objects are
evaluated in --jobs forked processes (default min(4, CPUs)).

Errors (a missing file, no /fit/poses, no dexrig.config, unreadable meshes or calibration): a
message on stderr naming the file, exit code 2.
"""
import json
import multiprocessing
import os
import re
import sys
import tomllib
import zlib

import numpy as np
from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory

sys.dont_write_bytecode = True  # no __pycache__ in the source tree
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import eval_reference  # noqa: E402

NO_POSE = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
UNITS = {"m": 1.0, "mm": 0.001, "cm": 0.01}
DEPTH_UNIT_M = 0.001
CALIB_RE = re.compile(r"^/cam/(.+)/calibration$")
DEPTH_RE = re.compile(r"^/cam/(.+)/depth$")


class Fail(Exception):
    """An input error: the message names the file; exit code 2."""


def warn(msg):
    sys.stderr.write("eval_recording.py: warning: %s\n" % msg)


# --- MCAP reading ----------------------------------------------------------------------------


def open_reader(f):
    """The indexed reader, or for a file without a readable summary (its writer was killed)
    the linear one."""
    try:
        if make_reader(f).get_summary() is not None:
            f.seek(0)
            return make_reader(f)
    except Exception:
        pass
    f.seek(0)
    return NonSeekingReader(f)


def iter_messages(path, wanted):
    """(schema, channel, message) of the topics for which wanted(topic) is true, in file order.
    Read linearly (NonSeekingReader: one chunk at a time; the indexed reader's
    log_time_order=False decompresses every chunk before it yields the first message, ~300 MB
    on a 60-set recording); a file cut off mid-way is read as far as it goes, with a warning."""
    with open(path, "rb") as f:
        try:
            for schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                if wanted(channel.topic):
                    yield schema, channel, message
        except Exception as e:  # a truncated last chunk
            warn("%s: stopped reading at %s: %s" % (path, type(e).__name__, e))


def read_config_metadata(path):
    with open(path, "rb") as f:
        try:
            for m in open_reader(f).iter_metadata():
                if m.name == "dexrig.config":
                    return dict(m.metadata)
        except Exception as e:
            raise Fail("%s: no dexrig.config metadata record (reading stopped: %s: %s)" % (path, type(e).__name__, e))
    raise Fail("%s: no dexrig.config metadata record" % path)


class Protobuf:
    def __init__(self):
        self.factory = DecoderFactory()
        self.decoders = {}

    def decode(self, schema, message):
        if schema.id not in self.decoders:
            self.decoders[schema.id] = self.factory.decoder_for("protobuf", schema)
        return self.decoders[schema.id](message.data)


def read_truth(path):
    """/truth/poses by frame_slot (the last message of a slot wins)."""
    truth = {}
    for _s, _channel, message in iter_messages(path, lambda t: t == "/truth/poses"):
        body = json.loads(message.data)
        truth[int(body["frame_slot"])] = body
    return truth


def read_first_pass(path, want_truth):
    """Everything but the depth images: sets, truth (if want_truth), calibrations (the first
    per serial), camera poses (the first world -> cam/<serial>), and the depth topics."""
    pb = Protobuf()
    sets, truth, calib, poses = [], {}, {}, {}
    first = {"/fit/poses", "/tf"} | ({"/truth/poses"} if want_truth else set())
    depth_topics = set()

    def wanted(topic):
        if DEPTH_RE.match(topic):
            depth_topics.add(topic)
            return False
        return topic in first or CALIB_RE.match(topic) is not None

    for schema, channel, message in iter_messages(path, wanted):
        topic = channel.topic
        if topic == "/fit/poses":
            sets.append(json.loads(message.data))
        elif topic == "/truth/poses":
            body = json.loads(message.data)
            truth[int(body["frame_slot"])] = body
        elif topic == "/tf":
            if channel.message_encoding != "protobuf":
                continue
            for tr in pb.decode(schema, message).transforms:
                if tr.parent_frame_id != "world" or not tr.child_frame_id.startswith("cam/"):
                    continue
                serial = tr.child_frame_id[len("cam/") :]
                if serial not in poses:
                    t, q = tr.translation, tr.rotation
                    poses[serial] = [q.x, q.y, q.z, q.w, t.x, t.y, t.z]
        else:
            m = CALIB_RE.match(topic)
            if m and m.group(1) not in calib and channel.message_encoding == "protobuf":
                c = pb.decode(schema, message)
                if len(c.K) < 9:
                    raise Fail("%s: %s: K has %d values" % (path, topic, len(c.K)))
                calib[m.group(1)] = {
                    "serial": m.group(1),
                    "fx": float(c.K[0]),
                    "fy": float(c.K[4]),
                    "cx": float(c.K[2]),
                    "cy": float(c.K[5]),
                    "width": int(c.width),
                    "height": int(c.height),
                }
    return sets, truth, calib, poses, sorted(depth_topics)


def read_depth(path, depth_topics, wanted, serials):
    """Second pass: the depth images of `wanted` {capture ns: frame_slot} and cameras
    `serials`; {(frame_slot, serial): (zlib bytes, width, height, step, encoding)}."""
    pb = Protobuf()
    images = {}
    if not depth_topics or not wanted:
        return images
    for schema, channel, message in iter_messages(path, lambda t: t in depth_topics):
        m = DEPTH_RE.match(channel.topic)
        if not m or m.group(1) not in serials or channel.message_encoding != "protobuf":
            continue
        img = pb.decode(schema, message)
        ns = int(img.timestamp.seconds) * 1000000000 + int(img.timestamp.nanos)
        if ns not in wanted:
            continue
        images[(wanted[ns], m.group(1))] = (
            zlib.compress(img.data, 1),
            int(img.width),
            int(img.height),
            int(img.step),
            img.encoding,
        )
    return images


def decode_depth(entry, where):
    """As eval_reference.load_depth: float64 metres, 0 where there is no measurement."""
    blob, w, h, step, encoding = entry
    data = zlib.decompress(blob)
    if encoding not in ("16UC1", "mono16"):
        raise Fail("%s: depth encoding '%s' (want 16UC1)" % (where, encoding))
    step = step or 2 * w
    if step < 2 * w or len(data) < step * (h - 1) + 2 * w:
        raise Fail("%s: depth %dx%d step %d with %d bytes" % (where, w, h, step, len(data)))
    rows = np.frombuffer(data, dtype=np.uint8, count=step * (h - 1) + 2 * w)
    if step == 2 * w:
        d = rows.view("<u2").reshape(h, w)
    else:
        padded = np.zeros(step * h, dtype=np.uint8)
        padded[: len(rows)] = rows
        d = padded.reshape(h, step)[:, : 2 * w].copy().view("<u2")
    return d.astype(np.float64) * DEPTH_UNIT_M


# --- objects -----------------------------------------------------------------------------------


def load_obj(path, scale):
    pts, faces = [], []
    try:
        with open(path, "r", errors="replace") as f:
            for line_no, line in enumerate(f, 1):
                tok = line.split()
                if not tok:
                    continue
                if tok[0] == "v":
                    pts.append([float(tok[1]), float(tok[2]), float(tok[3])])
                elif tok[0] == "f":
                    idx = []
                    for ref in tok[1:]:
                        i = int(ref.split("/")[0])
                        if i > 0:
                            i -= 1
                        elif i < 0:
                            i += len(pts)
                        else:
                            raise Fail("%s:%d: vertex index 0" % (path, line_no))
                        if not 0 <= i < len(pts):
                            raise Fail("%s:%d: vertex index out of range" % (path, line_no))
                        idx.append(i)
                    for k in range(1, len(idx) - 1):
                        faces.append([idx[0], idx[k], idx[k + 1]])
    except OSError as e:
        raise Fail("%s: %s" % (path, e.strerror or e))
    except (ValueError, IndexError) as e:
        raise Fail("%s: OBJ: %s" % (path, e))
    if not pts:
        raise Fail("%s: no vertices" % path)
    points = np.array(pts, dtype=np.float64) * scale
    return points, np.array(faces, dtype=np.int64).reshape(-1, 3)


def diameter(points, chunk=256):
    """Exact max distance between two vertices. A pair (a, b) at distance d0 is found first (the
    vertex farthest from the centroid c, then the vertex farthest from it); a pair farther
    apart than d0 needs |p - c| >= d0 - max|p - c| at both ends, so only those vertices are
    compared, all pairs, in chunks (< 100 MB)."""
    c = points.mean(axis=0)
    r = np.sqrt(((points - c) ** 2).sum(axis=1))
    a = points[int(r.argmax())]
    best = float(((points - a) ** 2).sum(axis=1).max())
    keep = points[r >= np.sqrt(best) - r.max() - 1e-9]
    for s in range(0, len(keep), chunk):
        d2 = ((keep[s : s + chunk, None, :] - keep[None, s:, :]) ** 2).sum(axis=2)
        best = max(best, float(d2.max()))
    return float(np.sqrt(best))


# --- ADD-S nearest neighbours ------------------------------------------------------------------

LEAF = 64
_LEAVES = {}


def _leaves_of(pts):
    """The model's vertices (object frame) split at the median of the longest bounding-box side
    into leaves of <= LEAF vertices: (permutation grouping them by leaf, each leaf's first
    index, size, bounding box min and max)."""
    hit = _LEAVES.get(id(pts))
    if hit is not None and hit[0] is pts:
        return hit[1:]
    todo, done = [np.arange(len(pts))], []
    while todo:
        idx = todo.pop()
        if len(idx) <= LEAF:
            done.append(idx)
            continue
        p = pts[idx]
        ax = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
        order = np.argsort(p[:, ax], kind="stable")
        h = len(idx) // 2
        todo.append(idx[order[:h]])
        todo.append(idx[order[h:]])
    perm = np.concatenate(done)
    starts = np.cumsum([0] + [len(d) for d in done[:-1]])
    sizes = np.array([len(d) for d in done])
    q = pts[perm]
    lo = np.minimum.reduceat(q, starts, axis=0)
    hi = np.maximum.reduceat(q, starts, axis=0)
    _LEAVES.clear()
    _LEAVES[id(pts)] = (pts, perm, starts, sizes, lo, hi)
    return perm, starts, sizes, lo, hi


def _leaf_pairs(qi, li, starts, sizes):
    """(query, vertex) index pairs for every vertex of leaf li[k] with query qi[k]."""
    n = sizes[li]
    rep = np.repeat(np.arange(len(li)), n)
    k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    return qi[rep], starts[li[rep]] + k


def adi_pruned(R_e, t_e, R_g, t_g, pts, chunk=256):
    """eval_reference.adi with the same values: the same pairs' distances, computed the same
    way (((g - e) ** 2).sum() of the world-frame transformed vertices, sqrt of the minimum),
    but only for the estimated vertices that can be nearest. Per true vertex (taken into the
    estimate's object frame, where the leaves' boxes are), the exact distances to the vertices
    of the leaf with the nearest box give an upper bound; only the leaves whose box is not
    farther (slack: relative 1e-9, absolute 1e-12 m^2, far above rounding) are compared."""
    vals = np.concatenate([np.ravel(R_e), np.ravel(t_e), np.ravel(R_g), np.ravel(t_g), np.ravel(pts)])
    if not np.all(np.isfinite(vals)) or len(pts) <= 4 * LEAF:
        return _reference_adi(R_e, t_e, R_g, t_g, pts)
    pe = eval_reference.transform_pts_Rt(pts, R_e, t_e)
    pg = eval_reference.transform_pts_Rt(pts, R_g, t_g)
    perm, starts, sizes, lo, hi = _leaves_of(pts)
    q = pe[perm]
    go = (pg - t_e).dot(R_e)
    nn = np.empty(len(pg))
    for s in range(0, len(pg), chunk):
        g, gq = pg[s : s + chunk], go[s : s + chunk]
        m = len(g)
        gap = np.maximum(np.maximum(lo[None] - gq[:, None], gq[:, None] - hi[None]), 0.0)
        lb2 = (gap * gap).sum(axis=2)
        a, b = _leaf_pairs(np.arange(m), lb2.argmin(axis=1), starts, sizes)
        d2 = ((g[a] - q[b]) ** 2).sum(axis=1)
        ub2 = np.minimum.reduceat(d2, np.searchsorted(a, np.arange(m)))
        qi, li = np.nonzero(lb2 <= ub2[:, None] * (1.0 + 1e-9) + 1e-12)
        a, b = _leaf_pairs(qi, li, starts, sizes)
        d2 = ((g[a] - q[b]) ** 2).sum(axis=1)
        nn[s : s + chunk] = np.sqrt(np.minimum.reduceat(d2, np.searchsorted(a, np.arange(m))))
    return nn.mean()


_reference_adi = eval_reference.adi


def load_objects(fit_path, meta):
    if "toml" not in meta:
        raise Fail("%s: dexrig.config has no 'toml'" % fit_path)
    try:
        cfg = tomllib.loads(meta["toml"])
    except tomllib.TOMLDecodeError as e:
        raise Fail("%s: dexrig.config toml: %s" % (fit_path, e))
    base = meta.get("base_dir", "")
    objects = []
    for k, o in enumerate(cfg.get("object", [])):
        name = o.get("name")
        mesh = o.get("mesh")
        if not name or not mesh:
            raise Fail("%s: dexrig.config object[%d]: no name or mesh (builtin shapes are not "
                       "supported here)" % (fit_path, k))
        units = o.get("units", "m")
        if units not in UNITS:
            raise Fail("%s: dexrig.config object[%d].units '%s'" % (fit_path, k, units))
        path = mesh if os.path.isabs(mesh) else os.path.join(base, mesh)
        if not path.lower().endswith(".obj"):
            raise Fail("%s: object %s: mesh %s is not an OBJ file" % (fit_path, name, path))
        points, faces = load_obj(path, UNITS[units])
        objects.append({
            "name": name,
            "points": points,
            "faces": faces,
            "diameter_m": diameter(points),
            "symmetries": symmetry_transformations(MODELS_INFO.get(str(o.get("ycb_id")), {})),
            "frames": [],
        })
    return objects


# --- symmetries (bop_toolkit misc.get_symmetry_transformations, max_sym_disc_step 0.01) ---------

MODELS_INFO = {}


def rotation_matrix(angle, direction):
    """bop_toolkit transform.rotation_matrix(angle, direction)[:3, :3]."""
    sina, cosa = np.sin(angle), np.cos(angle)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.sqrt(np.dot(d, d))
    R = np.diag([cosa, cosa, cosa])
    R += np.outer(d, d) * (1.0 - cosa)
    d = d * sina
    R += np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    return R


def symmetry_transformations(info, max_sym_disc_step=0.01):
    """The identity, the discrete symmetries (4x4 row-major, t in mm) and each continuous one
    (axis, offset in mm) discretised into ceil(pi / step) rotations, combined as bop_toolkit
    does; translations in metres."""
    disc = [(np.eye(3), np.zeros(3))]
    for sym in info.get("symmetries_discrete", []):
        T = np.reshape(np.asarray(sym, dtype=np.float64), (4, 4))
        disc.append((T[:3, :3], T[:3, 3] / 1000.0))
    cont = []
    for sym in info.get("symmetries_continuous", []):
        axis = np.asarray(sym["axis"], dtype=np.float64)
        offset = np.asarray(sym["offset"], dtype=np.float64) / 1000.0
        count = int(np.ceil(np.pi / max_sym_disc_step))
        step = 2.0 * np.pi / count
        for i in range(0, count):
            R = rotation_matrix(i * step, axis)
            cont.append((R, -R.dot(offset) + offset))
    out = []
    for Rd, td in disc:
        if cont:
            for Rc, tc in cont:
                out.append((Rc.dot(Rd), Rc.dot(td) + tc))
        else:
            out.append((Rd, td))
    return [{"R": R.tolist(), "t": t.tolist()} for R, t in out]


# --- main ----------------------------------------------------------------------------------------


_JOB = None


def _evaluate_one(k):
    objects, cams, depth_of = _JOB
    return eval_reference.evaluate_object(objects[k], cams, depth_of)


def evaluate_objects(objects, cams, depth_of, jobs):
    """eval_reference.evaluate_object per object, in `jobs` forked processes (they share the
    depth images read so far; each returns its (series, report))."""
    global _JOB
    jobs = max(1, min(jobs, len(objects)))
    if jobs == 1 or "fork" not in multiprocessing.get_all_start_methods():
        return [eval_reference.evaluate_object(o, cams, depth_of) for o in objects]
    _JOB = (objects, cams, depth_of)
    try:
        with multiprocessing.get_context("fork").Pool(jobs) as pool:
            return pool.map(_evaluate_one, range(len(objects)), chunksize=1)
    finally:
        _JOB = None


def keypoints_present(kps):
    return kps is not None and len(kps) == 21 and any(float(v) != 0.0 for p in kps for v in p)


def run(fit_path, truth_path, with_series, jobs=1):
    for p in [fit_path] + ([truth_path] if truth_path else []):
        if not os.path.isfile(p):
            raise Fail("%s: no such file" % p)
    meta = read_config_metadata(fit_path)
    sets, truth, calib, poses, depth_topics = read_first_pass(fit_path, truth_path is None)
    if not sets:
        raise Fail("%s: no /fit/poses messages" % fit_path)
    if truth_path is not None:
        truth = read_truth(truth_path)
    objects = load_objects(fit_path, meta)

    cams = []
    for serial in sorted(calib):
        if serial not in poses:
            raise Fail("%s: camera %s has a calibration but no /tf world -> cam/%s" % (fit_path, serial, serial))
        cams.append(dict(calib[serial], T_world_camera=poses[serial]))

    missed = [0] * len(objects)
    hand_frames, hand_missed = [], 0
    slots_seen, named = {}, set()
    wanted = {}  # capture ns -> frame_slot of sets with an evaluated object frame
    for s in sets:
        slot = int(s["frame_slot"])
        if slot in slots_seen and slots_seen[slot] != int(s["capture_unix_ns"]):
            warn("%s: frame_slot %d appears with two capture times (depth keyed by slot)" % (fit_path, slot))
        slots_seen[slot] = int(s["capture_unix_ns"])
        t = truth.get(slot)
        if t is None:
            continue
        est_objs = s.get("objects") or []
        t_objs = t.get("objects") or []
        for k, obj in enumerate(objects):
            if k >= len(t_objs) or t_objs[k] is None or [float(v) for v in t_objs[k]] == NO_POSE:
                continue
            est = est_objs[k] if k < len(est_objs) else None
            if est is not None and est.get("name") != obj["name"] and (k, est.get("name")) not in named:
                named.add((k, est.get("name")))
                warn("%s: /fit/poses object %d is '%s', the configuration's is '%s'" % (fit_path, k, est.get("name"), obj["name"]))
            pose = None if est is None else est.get("pose_xyzw_t")
            if pose is None:
                missed[k] += 1
                continue
            obj["frames"].append({"frame_slot": slot, "est": pose, "gt": t_objs[k]})
            wanted[int(s["capture_unix_ns"])] = slot
        if keypoints_present(t.get("keypoints")):
            hand = s.get("hand")
            if hand is None:
                hand_missed += 1
            elif len(hand.get("keypoints") or []) == 21:
                hand_frames.append({"frame_slot": slot, "est": hand["keypoints"], "gt": t["keypoints"]})

    for key, value in meta.items():
        if key.startswith("depth_unit_m/") and abs(float(value) - DEPTH_UNIT_M) > 1e-12:
            warn("%s: %s = %s, but depth is read as millimetres" % (fit_path, key, value))
    images = read_depth(fit_path, depth_topics, wanted, {c["serial"] for c in cams})

    def depth_of(frame_slot, serial):
        entry = images.get((int(frame_slot), serial))
        if entry is None:
            return None
        return decode_depth(entry, "%s: /cam/%s/depth of frame_slot %d" % (fit_path, serial, frame_slot))

    out = {
        "recording": fit_path,
        "truth": truth_path if truth_path is not None else fit_path,
        "sets": len(sets),
        "objects": {},
        "hand": None,
    }
    all_series = {}
    try:
        results = evaluate_objects(objects, cams, depth_of, jobs)
    except ValueError as e:  # eval_reference: a depth image of the wrong shape
        raise Fail("%s: %s" % (fit_path, e))
    for k, (series, report) in enumerate(results):
        report["missed"] = missed[k]
        out["objects"][objects[k]["name"]] = report
        all_series[objects[k]["name"]] = series
    if hand_frames:
        out["hand"] = eval_reference.evaluate_hand({"frames": hand_frames})
        out["hand"]["missed"] = hand_missed
    if with_series:
        out["series"] = all_series
    return out


USAGE = "usage: eval_recording.py FIT.mcap [--truth RAW.mcap] [--models-info models_info.json] [--series] [--jobs N] [--reference-adi]\n"


def main(argv):
    args = argv[1:]
    opts = {"--series": False, "--reference-adi": False}
    values = {"--truth": None, "--jobs": None, "--models-info": None}
    rest = []
    i = 0
    while i < len(args):
        a = args[i]
        if a in opts:
            opts[a] = True
        elif a in values:
            if i + 1 >= len(args):
                sys.stderr.write(USAGE)
                return 2
            values[a] = args[i + 1]
            i += 1
        else:
            rest.append(a)
        i += 1
    if len(rest) != 1 or rest[0].startswith("--"):
        sys.stderr.write(USAGE)
        return 2
    try:
        jobs = int(values["--jobs"]) if values["--jobs"] is not None else min(4, os.cpu_count() or 1)
    except ValueError:
        sys.stderr.write(USAGE)
        return 2
    if values["--models-info"] is not None:
        try:
            with open(values["--models-info"]) as f:
                MODELS_INFO.update(json.load(f))
        except (OSError, ValueError) as e:
            sys.stderr.write("eval_recording.py: %s: %s\n" % (values["--models-info"], e))
            return 2
    if not opts["--reference-adi"]:
        eval_reference.adi = adi_pruned
    try:
        out = run(rest[0], values["--truth"], opts["--series"], jobs)
    except Fail as e:
        sys.stderr.write("eval_recording.py: %s\n" % e)
        return 2
    json.dump(out, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
