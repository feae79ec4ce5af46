#!/usr/bin/env python3
"""The house rules of dexrig's source tree, checked from the tree and from `cargo tree`.

    python3 scripts/arch-check.py            # report every check; fail on a regression
    python3 scripts/arch-check.py --json     # the same, as one JSON object on stdout

Checks (issue [4/6], "Goals"):
  cycles      no import circle between the source files (modules) of a crate: `crate::m`
              references outside `#[cfg(test)]` blocks, crate roots (lib.rs, main.rs) left out
  long_fns    no function over 150 lines outside tests, examples and benches
  cli_fitd    `cargo tree -p dexrig -e normal` has no dexrig-fitd
  iceoryx2    dexrig-rig and dexrig-sim do not link iceoryx2
  fit_poses   exactly one source file outside tests spells the `/fit/poses` field names

A check that holds must keep holding (exit 1 otherwise). One that does not hold yet is held to
its baseline in scripts/arch-baseline.json: every cycle, long function and file listed there
may remain, nothing new may join them (exit 1 naming it). Run with --write-baseline after
removing some, so the baseline only shrinks.
"""

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASELINE = ROOT / "scripts" / "arch-baseline.json"
MAX_FN_LINES = 150
def workspace_members():
    """The workspace's member folders, from the root Cargo.toml's `members = [...]`."""
    text = (ROOT / "Cargo.toml").read_text()
    m = re.search(r"^members\s*=\s*\[([^\]]*)\]", text, re.M)
    if not m:
        sys.exit("arch-check: no `members = [...]` in Cargo.toml")
    return re.findall(r'"([^"]+)"', m.group(1))


# Every member, so a new crate is checked without editing this script.
CRATES = workspace_members()
# Keys of a `/fit/poses` message that no other message has: a file spelling four or more of
# them (as strings, or as the fields of a struct) spells the message.
FIT_POSES_KEYS = ["cameras_present", "cameras_missing", "budget_points", "max_passes",
                  "worker_taken", "detect_taken", "pose_xyzw_t"]


def strip_code(text):
    """The text with comments, string and char literals blanked (newlines kept)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            i = j
            continue
        if text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
            continue
        m = re.match(r'b?r(#*)"', text[i:i + 40])
        if m and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            end = '"' + m.group(1)
            j = text.find(end, i + m.end())
            j = n if j < 0 else j + len(end)
            out.append('""' + re.sub(r"[^\n]", " ", text[i:j])[2:])
            i = j
            continue
        if c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append('"' + re.sub(r"[^\n]", " ", text[i + 1:j]) + '"')
            i = j + 1
            continue
        if c == "'":
            if i + 2 < n and text[i + 1] != "\\" and text[i + 2] == "'":
                out.append("' '")
                i += 3
                continue
            if i + 1 < n and text[i + 1] == "\\":
                j = text.find("'", i + 2)
                out.append("' '")
                i = j + 1
                continue
        out.append(c)
        i += 1
    return "".join(out)


def block_end(code, start):
    """Index after the brace block opening at `code[start] == '{'`."""
    depth = 0
    for j in range(start, len(code)):
        if code[j] == "{":
            depth += 1
        elif code[j] == "}":
            depth -= 1
            if depth == 0:
                return j + 1
    return len(code)


def test_blocks(code):
    """(start, end) character ranges of `#[cfg(test)]` items."""
    spans = []
    for m in re.finditer(r"#\[cfg\(test\)\]", code):
        b = code.find("{", m.end())
        semi = code.find(";", m.end())
        if b < 0 or (0 <= semi < b):
            continue
        spans.append((m.start(), block_end(code, b)))
    return spans


def source_files(crate):
    src = ROOT / crate / "src"
    return sorted(p for p in src.rglob("*.rs")) if src.is_dir() else []


def long_functions():
    found = []
    for crate in CRATES:
        for p in source_files(crate):
            code = strip_code(p.read_text())
            tests = test_blocks(code)
            for m in re.finditer(r"(?m)^[ \t]*(?:pub(?:\([\w:]+\))? )?(?:const )?(?:async )?"
                                 r"(?:unsafe )?(?:extern \"C\" )?fn (\w+)", code):
                if any(a <= m.start() < b for a, b in tests):
                    continue
                b = code.find("{", m.end())
                semi = code.find(";", m.end())
                if b < 0 or (0 <= semi < b):
                    continue
                e = block_end(code, b)
                first = code.count("\n", 0, m.start()) + 1
                last = code.count("\n", 0, e) + 1
                lines = last - first + 1
                if lines > MAX_FN_LINES:
                    rel = p.relative_to(ROOT)
                    found.append({"fn": f"{rel}::{m.group(1)}", "lines": lines})
    return sorted(found, key=lambda f: f["fn"])


def module_of(crate, p):
    rel = p.relative_to(ROOT / crate / "src").with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "mod":
        parts = parts[:-1]
    return parts[0] if parts else None


def cycles():
    found = []
    for crate in CRATES:
        files = source_files(crate)
        edges = {}
        for p in files:
            if p.parent == ROOT / crate / "src" and p.name in ("lib.rs", "main.rs"):
                continue
            if "bin" in p.relative_to(ROOT / crate / "src").parts:
                continue
            me = module_of(crate, p)
            code = strip_code(p.read_text())
            for a, b in reversed(test_blocks(code)):
                code = code[:a] + code[b:]
            refs = set(re.findall(r"\bcrate::(\w+)", code))
            # `use crate::{a, b::c}` groups
            for g in re.findall(r"\bcrate::\{([^}]*)\}", code):
                refs.update(re.findall(r"(?:^|,)\s*(\w+)", g))
            mods = {module_of(crate, q) for q in files}
            edges.setdefault(me, set()).update(r for r in refs if r in mods and r != me)
        for scc in strongly_connected(edges):
            if len(scc) > 1:
                found.append(f"{crate}: " + " <-> ".join(sorted(scc)))
    return sorted(found)


def strongly_connected(edges):
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                on.discard(w)
                scc.append(w)
                if w == v:
                    break
            out.append(scc)

    sys.setrecursionlimit(10000)
    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def tree(package):
    r = subprocess.run(["cargo", "tree", "-p", package, "-e", "normal", "--locked", "--prefix",
                        "none"], cwd=ROOT, capture_output=True, text=True, check=True)
    return {line.split(" ")[0] for line in r.stdout.splitlines() if line}


def fit_poses_files():
    """Files that define or spell the message's fields: as strings ("cameras_present", in a
    json! literal, a hand-written schema or a parser) or as the fields of a struct (`pub
    cameras_present:`). A struct literal that fills the one definition (`FitPoses { … }`) is
    checked by the compiler and does not count."""
    found = []
    for crate in CRATES:
        for p in source_files(crate):
            code = p.read_text()
            spelled = sum(1 for k in FIT_POSES_KEYS
                          if re.search(rf'"{k}"|\\"{k}\\"|\bpub {k}\s*:', code))
            if spelled >= 4:
                found.append(str(p.relative_to(ROOT)))
    return sorted(found)


def main():
    report = {
        "cycles": cycles(),
        "long_fns": long_functions(),
        "cli_links_fitd": "dexrig-fitd" in tree("dexrig"),
        "iceoryx2_in": [c for c in ("dexrig-rig", "dexrig-sim") if "iceoryx2" in tree(c)],
        "fit_poses_files": fit_poses_files(),
    }
    if "--write-baseline" in sys.argv:
        BASELINE.write_text(json.dumps({
            "cycles": report["cycles"],
            "long_fns": [f["fn"] for f in report["long_fns"]],
            "cli_links_fitd": report["cli_links_fitd"],
            "fit_poses_files": report["fit_poses_files"],
        }, indent=1) + "\n")
    base = json.loads(BASELINE.read_text()) if BASELINE.is_file() else {}
    bad = []
    bad += [f"new import circle: {c}" for c in report["cycles"] if c not in base.get("cycles", [])]
    bad += [f"new function over {MAX_FN_LINES} lines: {f['fn']} ({f['lines']} lines)"
            for f in report["long_fns"] if f["fn"] not in base.get("long_fns", [])]
    if report["cli_links_fitd"] and not base.get("cli_links_fitd", False):
        bad.append("the cli links dexrig-fitd again")
    bad += [f"{c} links iceoryx2" for c in report["iceoryx2_in"]]
    allowed = set(base.get("fit_poses_files", [])) or None
    if len(report["fit_poses_files"]) > 1 and (allowed is None or
                                               not set(report["fit_poses_files"]) <= allowed):
        bad.append("the /fit/poses field names are spelled in a new file: "
                   + ", ".join(report["fit_poses_files"]))
    report["regressions"] = bad
    if "--json" in sys.argv:
        print(json.dumps(report, indent=1))
    else:
        print(f"arch-check: {len(report['cycles'])} import circles, "
              f"{len(report['long_fns'])} functions over {MAX_FN_LINES} lines, "
              f"cli links dexrig-fitd: {report['cli_links_fitd']}, "
              f"iceoryx2 in rig/sim: {report['iceoryx2_in'] or 'no'}, "
              f"/fit/poses field names in {len(report['fit_poses_files'])} files")
        for c in report["cycles"]:
            print(f"  circle: {c}")
        for f in report["long_fns"]:
            print(f"  long: {f['fn']} ({f['lines']} lines)")
        for f in report["fit_poses_files"]:
            print(f"  /fit/poses spelled in: {f}")
    for b in bad:
        print(f"arch-check: {b}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
