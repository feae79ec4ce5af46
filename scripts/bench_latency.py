#!/usr/bin/env python3
"""Regenerates the pipeline latency section of BENCHMARKS.md from one run of
`dexrig bench latency --json` on this machine (named in the section): N capture processes
publishing pre-rendered sim frames at the frame rate, dexrig-fitd tracking and recording, the
per-stage latency from capture, dropped and partial sets, CPU per process.
Raw JSON goes to bench-out/latency.json.

Usage: python3 scripts/bench_latency.py [--cameras 8] [--fps 30] [--seconds 60]"""
import argparse, json, subprocess, sys, time

from benchcommon import machine, replace_block
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEXRIG = ROOT / "target" / "release" / "dexrig"
OUT = ROOT / "bench-out"
BEGIN, END = "<!-- latency-table:begin -->", "<!-- latency-table:end -->"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cameras", default="8")
    ap.add_argument("--fps", default="30")
    ap.add_argument("--seconds", default="60")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    a = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "--locked", "-q", "--workspace", "--bins"], cwd=ROOT, check=True)
    OUT.mkdir(exist_ok=True)
    started = time.gmtime()
    cmd = ["bench", "latency", "--cameras", a.cameras, "--fps", a.fps, "--seconds", a.seconds, "--json"]
    out = subprocess.run([str(DEXRIG), *cmd], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"dexrig {' '.join(cmd)} failed ({out.returncode}):\n{out.stderr}")
    r = json.loads(out.stdout)
    (OUT / "latency.json").write_text(json.dumps(r, indent=1))
    f = lambda x: f"{x:.2f}"
    lines = [
        BEGIN,
        f"Command: `dexrig {' '.join(cmd)}` (via `python3 scripts/bench_latency.py`), "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', started)}, on {machine()}. One run; this box is "
        "shared and noisy, so read medians and compare rows of the same run.",
        "",
        f"Frames: `{r['source']}` — the {r['cameras']} capture processes publish frames rendered once at "
        "start, at the real frame rate, so the benchmark measures the pipeline and not the renderer. "
        f"{r['framesets']} frame sets, {r['frames']} fitted, **{r['framesets_partial']} partial, "
        f"{r['framesets_dropped']} dropped** (the tracker always takes the newest set; a set it had no time "
        f"for is dropped). Fused points per set: p50 {r['points_p50']:.0f}. Accuracy against the simulator's "
        f"truth over the run: object ADD-S mean {r['object_add_s_mm']['mean']:.2f} mm (max "
        f"{r['object_add_s_mm']['max']:.2f}), hand MPJPE mean {r['hand_mpjpe_mm']['mean']:.2f} mm (max "
        f"{r['hand_mpjpe_mm']['max']:.2f}).",
        "",
        "| stage, latency from capture (ms) | p50 | p90 | p99 | max |",
        "|---|---|---|---|---|",
    ]
    for name in r["stage_order"]:
        q = r["stages"].get(name)
        if q:
            lines.append(f"| {name} | {f(q['p50'])} | {f(q['p90'])} | {f(q['p99'])} | {f(q['max'])} |")
    q = r["fit_ms"]
    lines.append(f"| *fit (`fit_ms`): the joint hand + object solve, per set* | {f(q['p50'])} | {f(q['p90'])} | {f(q['p99'])} | {f(q['max'])} |")
    q = r["fusion_ms"]
    lines.append(f"| *fusion in the tracker: merge + voxel budget, per set* | {f(q['p50'])} | {f(q['p90'])} | {f(q['p99'])} | {f(q['max'])} |")
    q = r["tracker_ms"]
    lines.append(f"| *all tracker work per set (fusion, init, solve)* | {f(q['p50'])} | {f(q['p90'])} | {f(q['p99'])} | {f(q['max'])} |")
    lines.append("")
    lines.append("Back-projection and cropping run in the ingest thread as each frame arrives (inside "
                 "`received` → `frameset_complete`), so the tracker only merges and downsamples.")
    lines += ["", "| process | CPU (% of one core) |", "|---|---|"]
    for c in r["cpu"]:
        lines.append(f"| {c['name']} | {c['percent']:.1f} |")
    e2e = r["e2e_ms"]
    goals = r["goals"]
    verdict = lambda k: "met" if goals[k] else "**missed**"
    lines += [
        "",
        "Goals on this 2-core machine:",
        f"- end-to-end (capture → pose published) p99 ≤ 33 ms: {f(e2e['p99'])} ms, {verdict('e2e_p99_le_33ms')};",
        f"- 0 dropped frame sets over the run: {r['framesets_dropped']}, {verdict('zero_framesets_dropped')};",
        f"- fit p50 ≤ 10 ms: {f(r['fit_ms']['p50'])} ms, {verdict('fit_p50_le_10ms')}.",
        f"- The stage whose p99 grows most over the one before: **{r['slowest_stage']}**.",
        END,
    ]
    replace_block(a.out, BEGIN, END, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
