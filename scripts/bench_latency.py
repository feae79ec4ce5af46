#!/usr/bin/env python3
"""Regenerates the pipeline latency section of BENCHMARKS.md from `dexrig bench latency --json`
runs on this machine (named in the section), one per load, side by side in one invocation:
N capture processes publishing pre-rendered sim frames at the frame rate, dexrig-fitd tracking
and recording, the per-stage latency from capture, dropped and partial sets, the points the
control loop chose, CPU per process. `--load N` runs N busy threads beside the rig.
Raw JSON goes to bench-out/latency-load<N>.json.

With --baseline DIR (a checkout of an earlier commit, built with `cargo build --release
--workspace --bins`), the same runs of that build follow in the same invocation, its load
made by busy `bash` loops (older builds have no --load), as extra columns.

Usage: python3 scripts/bench_latency.py [--cameras 8] [--fps 30] [--seconds 60] [--loads 0,1]
                                        [--baseline DIR]"""
import argparse, json, subprocess, sys, time

from benchcommon import machine, replace_block
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEXRIG = ROOT / "target" / "release" / "dexrig"
OUT = ROOT / "bench-out"
BEGIN, END = "<!-- latency-table:begin -->", "<!-- latency-table:end -->"


def commit():
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True).stdout.strip()
    return out.stdout.strip() + (" (with uncommitted changes)" if dirty else "")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cameras", default="8")
    ap.add_argument("--fps", default="30")
    ap.add_argument("--seconds", default="60")
    ap.add_argument("--loads", default="0,1")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    ap.add_argument("--baseline", help="checkout of an earlier commit, built in release")
    a = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "--locked", "-q", "--workspace", "--bins"], cwd=ROOT, check=True)
    OUT.mkdir(exist_ok=True)
    started = time.gmtime()
    loads = [int(x) for x in a.loads.split(",")]
    runs, cmds = [], []
    for load in loads:
        cmd = ["bench", "latency", "--cameras", a.cameras, "--fps", a.fps, "--seconds", a.seconds,
               "--load", str(load), "--json"]
        out = subprocess.run([str(DEXRIG), *cmd], capture_output=True, text=True)
        if out.returncode != 0:
            sys.exit(f"dexrig {' '.join(cmd)} failed ({out.returncode}):\n{out.stderr}")
        r = json.loads(out.stdout)
        r["label"] = f"load {load}"
        (OUT / f"latency-load{load}.json").write_text(json.dumps(r, indent=1))
        runs.append(r)
        cmds.append(f"`dexrig {' '.join(cmd)}`")
    if a.baseline:
        base_dir = Path(a.baseline)
        base_bin = base_dir / "target" / "release" / "dexrig"
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=base_dir, capture_output=True,
                             text=True).stdout.strip()
        for load in loads:
            cmd = ["bench", "latency", "--cameras", a.cameras, "--fps", a.fps, "--seconds", a.seconds, "--json"]
            busy = [subprocess.Popen(["bash", "-c", "while :; do :; done"]) for _ in range(load)]
            try:
                out = subprocess.run([str(base_bin), *cmd], capture_output=True, text=True)
            finally:
                for b in busy:
                    b.kill()
                    b.wait()
            if out.returncode != 0:
                sys.exit(f"{base_bin} {' '.join(cmd)} failed ({out.returncode}):\n{out.stderr}")
            r = json.loads(out.stdout)
            r["label"] = f"{rev} load {load}"
            r["load"] = load
            # Older builds fitted a fixed budget and report only its median.
            r.setdefault("points", {"p50": r["points_p50"], "fixed": True})
            (OUT / f"latency-{rev}-load{load}.json").write_text(json.dumps(r, indent=1))
            runs.append(r)
        cmds.append(f"the same at commit {rev} (`{base_bin.relative_to(base_dir)} {' '.join(cmd)}` "
                    f"beside {', '.join(str(l) for l in loads)} busy bash loops)")
    f = lambda x: f"{x:.2f}"
    head = "| | " + " | ".join(r["label"] for r in runs) + " |"
    sep = "|---|" + "---|" * len(runs)
    row = lambda label, fn: f"| {label} | " + " | ".join(fn(r) for r in runs) + " |"
    lines = [
        BEGIN,
        f"Commands: {'; '.join(cmds)} (via `python3 scripts/bench_latency.py`), one after the other, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', started)}, commit {commit()}, on {machine()}. "
        "`load N` is N busy threads beside the rig for its whole length (a viewer or a copy job on "
        "the rig computer). One run each; this box is shared and noisy, so read medians and compare "
        "the columns of the same invocation.",
        "",
        f"Frames: `{runs[0]['source']}` — the {runs[0]['cameras']} capture processes publish frames "
        "rendered once at start, at the real frame rate, so the benchmark measures the pipeline and "
        "not the renderer. The tracker always takes the newest set; a set it had no time for is "
        "dropped and counted. The control loop (`track/src/budget.rs`) picks each set's point "
        "budget and LM pass cap so that capture → solved stays within 0.8 of the frame period.",
        "",
        head, sep,
        row("frame sets / fitted", lambda r: f"{r['framesets']} / {r['frames']}"),
        row("**dropped** / partial", lambda r: f"**{r['framesets_dropped']}** / {r['framesets_partial']}"),
        row("points per set p50 (min–max)", lambda r: f"{r['points']['p50']:.0f} (fixed budget)" if r['points'].get('fixed')
            else f"{r['points']['p50']:.0f} ({r['points']['min']:.0f}–{r['points']['max']:.0f})"),
        row("sets below max_points", lambda r: "— (no control loop)" if "budget_adapted_sets" not in r
            else f"{r['budget_adapted_sets']} of {r['frames']} (bounds {r['budget_points_range'][0]}–{r['budget_points_range'][1]})"),
        row("object ADD-S mean (max), mm", lambda r: f"{r['object_add_s_mm']['mean']:.2f} ({r['object_add_s_mm']['max']:.2f})"),
        row("hand MPJPE mean (max), mm", lambda r: f"{r['hand_mpjpe_mm']['mean']:.2f} ({r['hand_mpjpe_mm']['max']:.2f})"),
        row("dexrig-fitd CPU, % of a core", lambda r: f"{r['cpu'][0]['percent']:.0f}"),
        row("capture processes CPU, % of a core (all 8)", lambda r: f"{sum(c['percent'] for c in r['cpu'][1:]):.0f}"),
        "",
        "Latency from capture (ms), p50 / p99 (max):",
        "",
        head, sep,
    ]
    for name in runs[0]["stage_order"]:
        if all(name in r["stages"] for r in runs):
            lines.append(row(name, lambda r: f"{f(r['stages'][name]['p50'])} / {f(r['stages'][name]['p99'])} ({f(r['stages'][name]['max'])})"))
    for key, label in [("fit_ms", "*fit (`fit_ms`): the joint solve, per set*"),
                       ("fusion_ms", "*fusion in the tracker: merge + voxel budget*"),
                       ("tracker_ms", "*all tracker work per set (fusion, init, solve)*")]:
        lines.append(row(label, lambda r: f"{f(r[key]['p50'])} / {f(r[key]['p99'])} ({f(r[key]['max'])})"))
    lines += ["", "Back-projection and cropping run in the ingest thread as each frame arrives (inside "
              "`received`), so the tracker only merges and downsamples.", ""]
    base = next((r for r in runs if r["label"] == "load 0"), None)
    verdict = lambda ok: "met" if ok else "**missed**"
    lines.append("Goals of issue [1/6] (set for a 2-core 2.0 GHz Xeon about 2× slower than this machine):")
    for r in runs:
        if not r["label"].startswith("load"):
            continue
        e2e = r["e2e_ms"]["p99"]
        bound = 33.0 if r["load"] == 0 else 50.0
        text = (f"- load {r['load']}: {r['framesets_dropped']} sets dropped, "
                f"{verdict(r['framesets_dropped'] == 0)}; e2e p99 {f(e2e)} ms ≤ {bound:.0f} ms, {verdict(e2e <= bound)}")
        if base is not None and r is not base and base["object_add_s_mm"]["mean"] > 0 and base["hand_mpjpe_mm"]["mean"] > 0:
            ra = r["object_add_s_mm"]["mean"] / base["object_add_s_mm"]["mean"]
            rh = r["hand_mpjpe_mm"]["mean"] / base["hand_mpjpe_mm"]["mean"]
            text += (f"; ADD-S {ra:.2f}× and MPJPE {rh:.2f}× the unloaded run's (≤ 1.5×): "
                     f"{verdict(ra <= 1.5)}, {verdict(rh <= 1.5)}")
        lines.append(text + ".")
    lines.append(END)
    replace_block(a.out, BEGIN, END, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
