#!/usr/bin/env python3
"""Convert an official MANO model (MANO_RIGHT.pkl / MANO_LEFT.pkl) to the JSON that
dexrig loads (`dexrig_fit::hand::load_mano_json_file`).

    python3 scripts/mano_pkl_to_json.py MANO_RIGHT.pkl MANO_RIGHT.json

MANO comes only from the MANO website, under the MANO licence: bring your own copy, and never
commit or ship the .pkl or the JSON made from it.

The official .pkl was written by Python 2 with chumpy objects and a scipy sparse matrix in it.
This script needs only numpy: chumpy objects are read as stubs that keep their array (the
state key 'x'), and scipy.sparse csc/csr matrices are rebuilt densely from their pickled state
(data, indices, indptr, shape). Neither chumpy nor scipy is imported.

Written keys: v_template, f, weights, J_regressor (dense, 16 x V), kintree_table, shapedirs,
posedirs, hands_components, hands_mean, side ("right"/"left", from the file name or --side).
"""

import argparse
import json
import os
import pickle
import sys

import numpy as np


def _unwrap(value):
    """The plain numpy value behind a stub (recursively), else the value itself."""
    while isinstance(value, _Stub):
        value = value.array()
    return value


def _state_dict(state):
    """A pickled state is a dict, or (dict, slots) for classes with __slots__."""
    if isinstance(state, tuple) and len(state) == 2 and (state[0] is None or isinstance(state[0], dict)):
        merged = dict(state[0] or {})
        merged.update(state[1] or {})
        return merged
    if isinstance(state, dict):
        return state
    raise pickle.UnpicklingError("unexpected pickled state of type %s" % type(state).__name__)


class _Stub:
    """Stands in for a class we do not import; keeps the pickled state."""

    pickled_name = "?"
    state = {}  # replaced (never mutated) by __setstate__

    def __init__(self, *args, **kwargs):
        self.args = args

    def __setstate__(self, state):
        self.state = _state_dict(state)

    def __reduce__(self):  # never re-pickled
        raise TypeError("stub of %s cannot be pickled" % self.pickled_name)


class _ChumpyStub(_Stub):
    """A chumpy object: a Ch's value is the state key 'x'; a reordering.Select's is
    a.ravel()[idxs] (reshaped to preferred_shape when given)."""

    def array(self):
        s = self.state
        if "x" in s:
            return np.asarray(_unwrap(s["x"]))
        if "a" in s and "idxs" in s:
            out = np.asarray(_unwrap(s["a"])).ravel()[np.asarray(_unwrap(s["idxs"]), dtype=np.int64)]
            shape = s.get("preferred_shape")
            return out.reshape(shape) if shape is not None else out
        raise ValueError("chumpy object %s has no 'x' in its state (keys: %s)"
                         % (self.pickled_name, sorted(s)))


class _SparseStub(_Stub):
    """A scipy.sparse csc_matrix / csr_matrix, rebuilt as a dense array."""

    def array(self):
        s = self.state
        shape = s.get("_shape", s.get("shape"))
        fmt = s.get("format") or self.pickled_name.rsplit(".", 1)[-1][:3]
        if shape is None or fmt not in ("csc", "csr"):
            raise ValueError("cannot rebuild sparse matrix %s (format %r, keys %s)"
                             % (self.pickled_name, fmt, sorted(s)))
        data = np.asarray(_unwrap(s["data"]), dtype=np.float64)
        indices = np.asarray(_unwrap(s["indices"]), dtype=np.int64)
        indptr = np.asarray(_unwrap(s["indptr"]), dtype=np.int64)
        rows, cols = int(shape[0]), int(shape[1])
        major = cols if fmt == "csc" else rows
        if indptr.shape != (major + 1,) or indices.shape != data.shape:
            raise ValueError("inconsistent %s matrix %s" % (fmt, self.pickled_name))
        dense = np.zeros((rows, cols), dtype=np.float64)
        for m in range(major):
            lo, hi = indptr[m], indptr[m + 1]
            if fmt == "csc":
                dense[indices[lo:hi], m] += data[lo:hi]
            else:
                dense[m, indices[lo:hi]] += data[lo:hi]
        return dense


def _stub_class(base, module, name):
    return type(name, (base,), {"pickled_name": module + "." + name})


class ManoUnpickler(pickle.Unpickler):
    """Maps chumpy and scipy.sparse classes to stubs; everything else loads as usual."""

    def find_class(self, module, name):
        if module == "chumpy" or module.startswith("chumpy."):
            return _stub_class(_ChumpyStub, module, name)
        if module.startswith("scipy.sparse") and name in ("csc_matrix", "csr_matrix"):
            return _stub_class(_SparseStub, module, name)
        if module.startswith("scipy"):
            raise pickle.UnpicklingError("unsupported scipy class %s.%s in the MANO file" % (module, name))
        try:
            return super().find_class(module, name)
        except (ImportError, AttributeError):
            # numpy 2 renamed numpy.core to numpy._core.
            if module.startswith("numpy.core"):
                return super().find_class("numpy._core" + module[len("numpy.core"):], name)
            raise


def load_mano_pkl(path):
    """The MANO .pkl as a dict; values are still stubs where chumpy/scipy pickled them
    (to_document unwraps the keys it needs, so the others cannot fail the conversion)."""
    with open(path, "rb") as fh:
        raw = ManoUnpickler(fh, encoding="latin1").load()
    if not isinstance(raw, dict):
        raise ValueError("%s: expected a dict, found %s" % (path, type(raw).__name__))
    return raw


# key -> expected shape; None stands for V (the number of vertices)
SHAPES = {
    "v_template": (None, 3),
    "f": ("F", 3),
    "weights": (None, 16),
    "J_regressor": (16, None),
    "kintree_table": (2, 16),
    "shapedirs": (None, 3, 10),
    "posedirs": (None, 3, 135),
    "hands_components": (45, 45),
    "hands_mean": (45,),
}


def side_from_name(path):
    base = os.path.basename(path).upper()
    if "LEFT" in base:
        return "left"
    if "RIGHT" in base:
        return "right"
    return None


def to_document(model, side):
    """The JSON document (a dict of nested lists) for dexrig."""
    missing = [k for k in SHAPES if k not in model]
    if missing:
        raise ValueError("missing keys: %s (present: %s)" % (missing, sorted(model)))
    arrays = {k: np.asarray(_unwrap(model[k])) for k in SHAPES}
    nv = arrays["v_template"].shape[0]
    doc = {}
    for key, want in SHAPES.items():
        a = arrays[key]
        ok = a.ndim == len(want) and all(w == "F" or a.shape[i] == (nv if w is None else w)
                                         for i, w in enumerate(want))
        if not ok:
            raise ValueError("%s has shape %s, expected %s (V = %d)" % (key, a.shape, want, nv))
        if key in ("f", "kintree_table"):
            doc[key] = a.astype(np.int64).tolist()
        else:
            a = a.astype(np.float64)
            if not np.all(np.isfinite(a)):
                raise ValueError("%s has non-finite values" % key)
            doc[key] = a.tolist()
    doc["side"] = side
    return doc


def _dims(nested):
    """The lists along the first element of each level of a nested list (for the shape)."""
    while isinstance(nested, list):
        yield nested
        nested = nested[0] if nested else None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pkl", help="MANO_RIGHT.pkl or MANO_LEFT.pkl from the MANO website")
    ap.add_argument("json", help="output JSON path")
    ap.add_argument("--side", choices=["right", "left"], help="default: from the file name")
    args = ap.parse_args(argv)
    side = args.side or side_from_name(args.pkl)
    if side is None:
        ap.error("cannot tell the side from %r: pass --side right|left" % args.pkl)
    model = load_mano_pkl(args.pkl)
    doc = to_document(model, side)
    with open(args.json, "w") as fh:
        json.dump(doc, fh, allow_nan=False, separators=(",", ":"))
    print("%s -> %s (side %s)" % (args.pkl, args.json, side))
    for key in SHAPES:
        print("  %-16s %s" % (key, tuple(len(r) for r in _dims(doc[key]))))
    skipped = sorted(k for k in model if k not in SHAPES)
    if skipped:
        print("  not written: %s" % ", ".join(skipped))
    return 0


if __name__ == "__main__":
    sys.exit(main())
