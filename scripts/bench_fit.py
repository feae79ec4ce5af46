#!/usr/bin/env python3
"""Regenerates the hand + object fit table in BENCHMARKS.md from `dexrig bench fit --json`, in
one run on one machine (named in the table). Usage: python3 scripts/bench_fit.py [--frames N]."""
import argparse, json, os, subprocess, sys, time

from benchcommon import machine, replace_block
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEXRIG = ROOT / "target" / "release" / "dexrig"
BEGIN, END = "<!-- fit-table:begin -->", "<!-- fit-table:end -->"




def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", default="60")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    a = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "--locked", "-q", "-p", "dexrig"], cwd=ROOT, check=True)
    configs = [(p, t, [], "grid 2 mm, 4 passes max") for p in (10000, 20000) for t in (1, 2)]
    configs += [(20000, 2, ["--exact-object"], "exact object BVH"), (20000, 2, ["--max-iterations", "3"], "grid, 3 passes max")]
    rows = []
    for points, threads, extra, label in configs:
        out = subprocess.run([DEXRIG, "bench", "fit", "--points", str(points), "--threads", str(threads), "--frames", a.frames, "--json", *extra],
                             capture_output=True, text=True, check=True).stdout
        r = json.loads(out)
        rows.append([f"{points // 1000}k ({r['points']})", str(threads), label, f"{r['fit_ms']['p50']:.1f}", f"{r['fit_ms']['p99']:.1f}",
                     f"{r['iterations']['p50']:.0f}", f"{r['fk_skin_refit_ms']:.2f}", f"{r['linearize_ms']:.2f}",
                     f"{r['hand_mpjpe_mm']:.2f}", f"{r['object_add_s_mm']:.2f}"])
        print(" | ".join(rows[-1]), file=sys.stderr)
    head = ["points (actual)", "threads", "object residuals", "fit ms p50", "fit ms p99", "LM passes p50", "FK+skin+refit ms",
            "one linearisation ms", "hand MPJPE mm", "object ADD-S mm"]
    table = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]
    stamp = f"Run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {machine()} by `python3 scripts/bench_fit.py` ({a.frames} frames each)."
    block = "\n".join([BEGIN, stamp, ""] + table + [END])
    path = Path(a.out)
    replace_block(path, BEGIN, END, block)
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
