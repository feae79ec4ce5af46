#!/usr/bin/env python3
"""Regenerates the hand + object fit table in BENCHMARKS.md from `dexrig bench fit --json`, in
one run on one machine (named in the table, with the git commit).

Usage: python3 scripts/bench_fit.py [--frames N] [--no-peers]

Beside the fits, the same run measures fcpw (the best closest-point peer) on the YCB drill with
20k points at 1 and 2 threads, before and after the fits, and normalises each fit by it:
`fcpw_equiv_queries` = fit p50 (s) x fcpw queries/s at the fit's thread count (the mean of the
two fcpw measurements) -- how many of the peer's exact closest-point queries one frame's fit
costs. It needs the peer virtualenv of ../shared/tools/peers/setup.sh (made when missing) and the
YCB meshes (../shared/data or $DEXRIG_DATA). Raw JSON goes to bench-out/fit.json."""
import argparse, json, os, subprocess, sys, time

from benchcommon import commit, machine, replace_block
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEXRIG = ROOT / "target" / "release" / "dexrig"
BEGIN, END = "<!-- fit-table:begin -->", "<!-- fit-table:end -->"
OUT = ROOT / "bench-out"
PEERS = ROOT.parent / "shared" / "tools" / "peers"
VENV = Path.home() / ".cache" / "dexrig-peers-venv"


def data_dir():
    d = os.environ.get("DEXRIG_DATA")
    return Path(d) if d else ROOT.parent / "shared" / "data"


def fcpw_rates(mesh, pts):
    """fcpw queries/s by thread count on `mesh` and `pts`."""
    out = subprocess.run([VENV / "bin" / "python", PEERS / "peer_sdf.py", "--mesh", mesh, "--points", pts, "--peers", "fcpw",
                          "--json"], capture_output=True, text=True, check=True).stdout
    return {r["threads"]: r["queries_per_s"] for r in json.loads(out) if r["peer"] == "fcpw"}




def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", default="60")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    ap.add_argument("--no-peers", action="store_true", help="no fcpw normalisation")
    a = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "--locked", "-q", "-p", "dexrig"], cwd=ROOT, check=True)
    OUT.mkdir(exist_ok=True)
    fcpw = None
    if not a.no_peers:
        drill = data_dir() / "ycb" / "035_power_drill.obj"
        if not drill.exists():
            sys.exit(f"YCB mesh not found at {drill}: set DEXRIG_DATA, or pass --no-peers")
        if not (VENV / "bin" / "python").exists():
            subprocess.run(["bash", str(PEERS / "setup.sh"), str(VENV)], check=True)
        pts = OUT / "fit_drill_20000.bin"
        subprocess.run([DEXRIG, "bench", "points", "--mesh", drill, "--count", "20000", "--shell", "0.005", "--out", pts],
                       capture_output=True, check=True)
        before = fcpw_rates(drill, pts)
    configs = [(p, t, [], "grid 2 mm, 4 passes max") for p in (10000, 20000) for t in (1, 2)]
    configs += [(20000, 2, ["--exact-object"], "exact object BVH"), (20000, 2, ["--max-iterations", "3"], "grid, 3 passes max")]
    rows, raw = [], []
    for points, threads, extra, label in configs:
        out = subprocess.run([DEXRIG, "bench", "fit", "--points", str(points), "--threads", str(threads), "--frames", a.frames, "--json", *extra],
                             capture_output=True, text=True, check=True).stdout
        r = json.loads(out)
        raw.append({"points": points, "threads": threads, "flags": extra, "fit": r})
        rows.append([f"{points // 1000}k ({r['points']})", str(threads), label, f"{r['fit_ms']['p50']:.1f}", f"{r['fit_ms']['p99']:.1f}",
                     f"{r['iterations']['p50']:.0f}", f"{r['fk_skin_refit_ms']:.2f}", f"{r['linearize_ms']:.2f}",
                     f"{r['hand_mpjpe_mm']:.2f}", f"{r['object_add_s_mm']:.2f}"])
        print(" | ".join(rows[-1]), file=sys.stderr)
    fcpw_note = ""
    if not a.no_peers:
        after = fcpw_rates(drill, pts)
        fcpw = {t: (before[t] + after[t]) / 2 for t in before if t in after}
        for row, x in zip(rows, raw):
            rate = fcpw.get(x["threads"])
            x["fcpw_queries_per_s"] = rate
            x["fcpw_equiv_queries"] = x["fit"]["fit_ms"]["p50"] / 1e3 * rate if rate else None
            row.append(f"{x['fcpw_equiv_queries']:,.0f}" if rate else "-")
        fcpw_note = (" fcpw on the drill, 20k points, in the same run: " +
                     ", ".join(f"{t} thread{'s' if t > 1 else ''} {before[t] / 1e6:.2f} then {after[t] / 1e6:.2f} M queries/s"
                               for t in sorted(fcpw)) + "; `fcpw_equiv_queries` = fit p50 × the mean of the two at the row's threads.")
    else:
        for row in rows:
            row.append("-")
    (OUT / "fit.json").write_text(json.dumps(raw, indent=1))
    head = ["points (actual)", "threads", "object residuals", "fit ms p50", "fit ms p99", "LM passes p50", "FK+skin+refit ms",
            "one linearisation ms", "hand MPJPE mm", "object ADD-S mm", "fcpw_equiv_queries"]
    table = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]
    stamp = (f"Run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {machine()}, commit {commit()}, "
             f"by `python3 scripts/bench_fit.py` ({a.frames} frames each).{fcpw_note}")
    block = "\n".join([BEGIN, stamp, ""] + table + [END])
    path = Path(a.out)
    replace_block(path, BEGIN, END, block)
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
