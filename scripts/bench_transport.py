#!/usr/bin/env python3
"""Regenerates the frame transport section of BENCHMARKS.md, in one run on one machine and git
commit (both named in the section): `dexrig bench transport --json` (the shared-memory floor, i.e.
the same iceoryx2 path with an empty payload, then iceoryx2 shared memory, then a copying Unix
socket; N publisher processes, same frames, one after the other in one invocation), once with all
cameras in one slot and once `--stagger`ed, and `dexrig bench sim-render --json` (the simulated
D415's time per frame per camera, old noise code beside the current one).
Raw JSON goes to bench-out/transport.json.

Usage: python3 scripts/bench_transport.py [--cameras 8] [--fps 30] [--seconds 20] [--frames 30]"""
import argparse, json, subprocess, sys, time

from benchcommon import commit, machine, replace_block
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEXRIG = ROOT / "target" / "release" / "dexrig"
OUT = ROOT / "bench-out"
BEGIN, END = "<!-- transport-table:begin -->", "<!-- transport-table:end -->"
FLOOR_GOAL = 1.5  # goal: shared memory's median at most 1.5x the floor's (empty payload, same path)
OLD_GOAL = 10.0  # the old goal: median latency at least 10x lower over shared memory than the socket


def run_json(args):
    out = subprocess.run([str(DEXRIG), *args], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"dexrig {' '.join(args)} failed ({out.returncode}):\n{out.stderr}")
    return json.loads(out.stdout)


def table(head, rows):
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cameras", default="8")
    ap.add_argument("--fps", default="30")
    ap.add_argument("--seconds", default="20")
    ap.add_argument("--frames", default="30", help="grasp slots per camera for sim-render")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    a = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "--locked", "-q", "-p", "dexrig"], cwd=ROOT, check=True)
    OUT.mkdir(exist_ok=True)
    started = time.gmtime()
    rev = commit()
    cmd = ["bench", "transport", "--cameras", a.cameras, "--fps", a.fps, "--seconds", a.seconds, "--json"]
    t = run_json(cmd)  # the command: all cameras publish in the same slot
    st = run_json(cmd + ["--stagger"])  # slots spread over the period: no collisions
    s = run_json(["bench", "sim-render", "--cameras", a.cameras, "--frames", a.frames, "--fps", a.fps, "--json"])
    (OUT / "transport.json").write_text(json.dumps({"transport": t, "transport_staggered": st, "sim_render": s}, indent=1))

    f3 = lambda x: f"{x:.3f}"
    rows = []
    for mode, r in [("same slot", t), ("staggered", st)]:
        for label, key in [("p50", "p50"), ("p99", "p99"), ("max", "max"), ("mean", "mean")]:
            fl, shm, uds = r["floor_ms"][key], r["shm_ms"][key], r["uds_ms"][key]
            rows.append([mode, label, f3(fl), f3(shm), f"**{shm / fl:.2f}×**", f3(uds), f"{uds / shm:.1f}×"])
    counts = []
    for mode, r in [("same slot", t), ("staggered", st)]:
        for label, k in [("floor (empty payload)", "floor"), ("shared memory", "shm"), ("Unix socket", "uds")]:
            c = r[k]
            counts.append([mode, label, str(c["sent"]), str(c["received"]), str(c["lost"]), str(c["late"]), str(c["corrupt"])])
    ok = lambda r: r["shm_over_floor_p50"] <= FLOOR_GOAL
    verdict = (f"**Goal (shared memory's median ≤ {FLOOR_GOAL}× the floor's, `shm_over_floor_p50`): "
               f"{'met' if ok(t) else 'not met'}** in this run with all cameras in one slot (the issue's command): "
               f"median {f3(t['shm_ms']['p50'])} ms over shared memory against {f3(t['floor_ms']['p50'])} ms for the "
               f"empty payload, **{t['shm_over_floor_p50']:.2f}×**; p99 {f3(t['shm_ms']['p99'])} against "
               f"{f3(t['floor_ms']['p99'])} ms. Staggered: median {f3(st['shm_ms']['p50'])} against "
               f"{f3(st['floor_ms']['p50'])} ms, **{st['shm_over_floor_p50']:.2f}×** "
               f"({'met' if ok(st) else 'not met'} staggered).")
    bound = t["uds_ms"]["p50"] / t["floor_ms"]["p50"]  # the best socket ÷ shm any payload could give
    verdict_socket = (f"The socket, same run: median {f3(t['uds_ms']['p50'])} ms, {t['ratio_p50']:.1f}× shared memory's "
                      f"(p99 {f3(t['uds_ms']['p99'])} ms, {t['ratio_p99']:.1f}×); staggered {f3(st['uds_ms']['p50'])} ms, "
                      f"{st['ratio_p50']:.1f}×. The old goal, a {OLD_GOAL:.0f}× lower median than the socket's, is "
                      + ("met in this run. " if t["ratio_p50"] >= OLD_GOAL else
                         (f"not met, and not reachable on this box: even the empty payload's median is only {bound:.1f}× "
                          f"below the socket's, and shared memory cannot go below its own floor. " if bound < OLD_GOAL else
                          f"not met; the empty payload's median is {bound:.1f}× below the socket's. "))
                      + "The floor, not the socket, is the reference shared memory is measured against.")
    ms = lambda m: f"{m['p50']:.2f} / {m['p99']:.2f}"
    render = [
        ["render (hand pose + skinning + z-buffer)", ms(s["render_ms"])],
        ["noise, old code (Box–Muller, libm round)", ms(s["noise_old_ms"])],
        ["noise σ(z) + 1 mm + min range, table normals", ms(s["noise_basic_ms"])],
        ["noise with shadows, edge holes, flying pixels (the sim's model)", ms(s["noise_edges_ms"])],
        ["quantise to u16 mm", ms(s["quantise_ms"])],
        ["**frame, old noise + old quantise**", ms(s["frame_before_ms"])],
        ["**frame, current sim**", ms(s["frame_ms"])],
    ]
    before_cores = int(a.cameras) * float(a.fps) * s["frame_before_ms"]["p50"] / 1e3
    block = [
        BEGIN,
        f"Run {time.strftime('%Y-%m-%d %H:%M UTC', started)} on {machine()}, commit {rev}, by `python3 scripts/bench_transport.py`. "
        "This box has 2 cores shared with other engineers' builds and is noisy: read the ratios within the run, "
        "and the tails (p99, max) as upper bounds.",
        "",
        f"### Publish → receive latency (`dexrig bench transport --cameras {t['cameras']} --fps {t['fps']:g} --seconds {t['seconds']:g}`)",
        "",
        f"{t['cameras']} publisher processes × {t['fps']:g} fps × {t['width']}×{t['height']} u16 ({t['frame_bytes']:,} bytes a frame), "
        f"{t['seconds']:g} s per run, in one invocation: the floor (the same shared-memory path with an empty payload) "
        "first, then shared memory, then the socket; the issue's command has all cameras "
        "publish in the same frame slot (hardware-synced cameras), the staggered run spreads them over the frame period. "
        f"Frames: {t['source']}. Receivers: {t['receivers']}.",
        "",
        *table(["slots", "ms", "floor (empty payload)", "shared memory", "shm ÷ floor", "Unix socket", "socket ÷ shm"], rows),
        "",
        *table(["slots", "transport", "sent", "received", "lost", "late slots", "corrupt"], counts),
        "",
        verdict,
        "",
        verdict_socket,
        "",
        f"### Simulated D415 per frame per camera (`dexrig bench sim-render --cameras {s['cameras']} --frames {s['frames']}`, one thread)",
        "",
        *table(["step", "ms p50 / p99"], render),
        "",
        f"{s['cameras']} cameras at {s['fps']:g} fps need {s['cores_needed']:.2f} cores with the current sim "
        f"({before_cores:.2f} with the old noise code). The edge model turns {100 * s['edge_hole_fraction']:.2f}% of pixels into "
        f"holes and {100 * s['flying_fraction']:.3f}% into flying pixels.",
        END,
    ]
    replace_block(Path(a.out), BEGIN, END, "\n".join(block))
    print("\n".join(block), file=sys.stderr)
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
