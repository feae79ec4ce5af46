#!/usr/bin/env python3
"""Regenerates the closest-point table in BENCHMARKS.md: dexrig beside the peer libraries
(fcpw, Open3D, libigl, pysdf) on exactly the same mesh and point files, in one run.

Usage: python3 scripts/bench_sdf.py [--no-peers] [--quick] [--out BENCHMARKS.md]

Needs: a release build of dexrig (built here), the YCB meshes (../shared/data or $DEXRIG_DATA),
and for peers the virtualenv made by ../shared/tools/peers/setup.sh (created when missing).
Every number in the table comes from this script; raw JSON goes to bench-out/sdf.json.
"""
import argparse, json, os, subprocess, sys, time

from benchcommon import commit, machine, replace_block
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench-out"
DEXRIG = ROOT / "target" / "release" / "dexrig"
BEGIN, END = "<!-- sdf-table:begin -->", "<!-- sdf-table:end -->"


def data_dir():
    d = os.environ.get("DEXRIG_DATA")
    return Path(d) if d else ROOT.parent / "shared" / "data"


def run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode != 0:
        sys.exit(f"command failed ({r.returncode}): {' '.join(map(str, cmd))}\n{r.stderr}")
    return r.stdout




def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--quick", action="store_true", help="20k points only")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    a = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    run(["cargo", "build", "--release", "--locked", "-q", "-p", "dexrig"], cwd=ROOT)
    ycb = data_dir() / "ycb" / "035_power_drill.obj"
    if not ycb.exists():
        sys.exit(f"YCB mesh not found at {ycb}: set DEXRIG_DATA to the folder holding ycb/")
    gen = OUT / "cylinder.obj"
    run([DEXRIG, "export-mesh", "--object", "cylinder", "--out", gen])
    meshes = [("035_power_drill (YCB)", ycb), ("generated cylinder", gen)]
    counts = [20000] if a.quick else [20000, 200000]
    venv = Path.home() / ".cache" / "dexrig-peers-venv"
    peers_ok = not a.no_peers
    if peers_ok and not (venv / "bin" / "python").exists():
        setup = ROOT.parent / "shared" / "tools" / "peers" / "setup.sh"
        print(f"creating peer virtualenv with {setup} ...", file=sys.stderr)
        subprocess.run(["bash", str(setup), str(venv)], check=True)
    rows, raw = [], []
    for label, mesh in meshes:
        for n in counts:
            pts = OUT / f"{mesh.stem}_{n}.bin"
            run([DEXRIG, "bench", "points", "--mesh", mesh, "--count", str(n), "--shell", "0.005", "--out", pts])
            peer = {}
            if peers_ok:
                peer_out = run([venv / "bin" / "python", ROOT.parent / "shared" / "tools" / "peers" / "peer_sdf.py",
                                "--mesh", mesh, "--points", pts, "--json"])
                for r in json.loads(peer_out):
                    peer[(r["peer"], r["threads"])] = r["queries_per_s"]
            for t in (1, 2):
                passes = "15" if n <= 20000 else "5"
                exact = json.loads(run([DEXRIG, "bench", "sdf", "--mesh", mesh, "--points", pts, "--threads", str(t),
                                        "--passes", passes, "--json"]))
                gated = json.loads(run([DEXRIG, "bench", "sdf", "--mesh", mesh, "--points", pts, "--threads", str(t),
                                        "--passes", passes, "--max-dist", "0.02", "--grid", "0.002", "--json"]))
                raw.append({"mesh": label, "points": n, "threads": t, "exact": exact, "gated": gated, "peers": {f"{k[0]}@{k[1]}": v for k, v in peer.items()}})
                best = max([v for (p, th), v in peer.items() if th == t] or [float("nan")])
                best_name = max([(v, p) for (p, th), v in peer.items() if th == t] or [(0, "-")])[1]
                g = gated["grid"]
                m = lambda x: f"{x / 1e6:.2f}"
                ratio = lambda x: f"{x / best:.2f}×" if best == best else "-"
                rows.append([label, str(exact["triangles"]), f"{n // 1000}k", str(t), m(exact["queries_per_s"]),
                             m(gated["queries_per_s"]), m(gated["warm_queries_per_s"]), m(g["queries_per_s"]),
                             f"{g['rms_error_m'] * 1e3:.3f} / {g['max_error_m'] * 1e3:.2f}", f"{gated['build_ms']:.0f} / {g['build_ms']:.0f}",
                             *[m(peer[(p, t)]) if (p, t) in peer else "-" for p in ("fcpw", "open3d", "igl", "pysdf")],
                             f"{ratio(exact['queries_per_s'])} ({best_name})", ratio(gated["warm_queries_per_s"]), ratio(g["queries_per_s"])])
                print(" | ".join(rows[-1]), file=sys.stderr)
    (OUT / "sdf.json").write_text(json.dumps(raw, indent=1))
    # Solver convergence: LM against the paper's first-order method, same data and starts.
    solve_rows = []
    for spec in ("builtin:box", str(ycb)):
        r = json.loads(run([DEXRIG, "bench", "solve", "--mesh", spec, "--json"]))
        for name, f in (("Levenberg–Marquardt", r["lm"]), ("gradient descent", r["gradient_descent"])):
            solve_rows.append([r["object"], str(r["points"]), name, f"{f['iterations_p50']:.0f}", f"{f['time_ms_p50']:.1f}",
                               f"{f['translation_error_mm_p50']:.3f}", f"{f['rotation_error_deg_p50']:.3f}", f"{f['add_s_mm_max']:.3f}"])
    # Frame-to-frame tracking in the offline demo: exact BVH against grid-then-exact.
    track_rows = []
    for flag in ([], ["--exact"]):
        r = json.loads(run([DEXRIG, "demo", "--offline", "--frames", "150", "--json", *flag]))
        track_rows.append(["exact BVH" if flag else "grid 2 mm + 2 exact", f"{r['points_p50']:.0f}", f"{r['iterations']['p50']:.0f}",
                           f"{r['fit_ms']['p50']:.2f}", f"{r['fit_ms']['p99']:.2f}", f"{r['object_add_s_mm']['mean']:.3f}",
                           f"{r['object_add_s_mm']['max']:.3f}", str(r["frames_lost"])])
    head = ["mesh", "tris", "points", "threads", "exact", "gated 2 cm", "gated+warm", "grid 2 mm", "grid err rms/max (mm)",
            "build BVH/grid (ms)", "fcpw", "Open3D", "libigl", "pysdf", "exact ÷ best peer", "warm ÷ best", "grid ÷ best"]
    table = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]
    stamp = f"Run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {machine()}, commit {commit()}, by `python3 scripts/bench_sdf.py`."
    solve_head = ["object", "points", "solver", "passes p50", "ms p50", "t err mm p50", "R err deg p50", "ADD-S mm max"]
    solve_table = ["| " + " | ".join(solve_head) + " |", "|" + "---|" * len(solve_head)] + ["| " + " | ".join(r) + " |" for r in solve_rows]
    track_head = ["fit", "points p50", "LM passes p50", "fit ms p50", "fit ms p99", "ADD-S mm mean", "ADD-S mm max", "lost"]
    track_table = ["| " + " | ".join(track_head) + " |", "|" + "---|" * len(track_head)] + ["| " + " | ".join(r) + " |" for r in track_rows]
    block = "\n".join([BEGIN, stamp, "", "### Closest point + gradient", "",
                       "Queries per second, in millions (median pass); peers best of 6, same files, same run.", ""] + table +
                      ["", "### Solver convergence (`dexrig bench solve`: 10 starts 20 mm / 10° off, 8-camera D415-like depth)", ""] + solve_table +
                      ["", "### Frame-to-frame tracking (`dexrig demo --offline --frames 150 --json [--exact]`, box, 8 cameras)", ""] + track_table + [END])
    path = Path(a.out)
    replace_block(path, BEGIN, END, block)
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
