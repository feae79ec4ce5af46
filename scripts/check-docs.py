#!/usr/bin/env python3
"""Checks the README, BENCHMARKS.md and the manual (docs/, an mdBook) against the tree.

    python3 scripts/check-docs.py

- every relative Markdown link points at a file that exists, and its `#anchor` (if any) at a
  heading of that file (GitHub's and mdBook's slug: lower case, punctuation dropped, spaces to
  hyphens);
- every `{{#include PATH}}` of the manual exists;
- docs/src/SUMMARY.md lists every chapter in docs/src, and every chapter it lists exists;
- every repository path written in backticks (`track/src/config.rs`, `scripts/test.sh`, …)
  is a file or folder git tracks (so the check gives on a clean clone what it gives here), or
  a place git ignores on purpose (an output such as `fuzz/logs/campaign.md`), so a renamed or
  removed file breaks the suite.

Exit 1 naming each broken reference (file:line).
"""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOP_DIRS = ["fit", "sim", "cli", "contract", "ipc-schema", "rig", "capture", "daemon", "tests",
            "eval", "salvage", "files", "scripts", "systemd", "fuzz", "docs", ".ci"]
PATH_RE = re.compile(r"`((?:%s)/[A-Za-z0-9_./-]*[A-Za-z0-9_/])`" % "|".join(
    re.escape(d) for d in TOP_DIRS))
LINK_RE = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def slug(heading):
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def anchors(path):
    out, fence = set(), False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            fence = not fence
        m = None if fence else re.match(r"^#{1,6} (.*)", line)
        if m:
            out.add(slug(m.group(1)))
    return out


def tracked():
    """Every file git tracks and every folder above one."""
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.split("\n")
    paths = set()
    for f in filter(None, out):
        parts = f.split("/")
        for k in range(1, len(parts) + 1):
            paths.add("/".join(parts[:k]))
    return paths


def ignored(path):
    return subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT).returncode == 0


def main():
    repo = tracked()
    docs = [ROOT / "README.md", ROOT / "BENCHMARKS.md"] + sorted((ROOT / "docs/src").glob("*.md"))
    bad = []
    for doc in docs:
        fence = False
        for n, line in enumerate(doc.read_text().splitlines(), 1):
            where = f"{doc.relative_to(ROOT)}:{n}"
            if line.startswith("```"):
                fence = not fence
            for target in LINK_RE.findall(line):
                if re.match(r"^[a-z]+:", target):
                    continue
                file, _, anchor = target.partition("#")
                dest = doc if not file else (doc.parent / file).resolve()
                if not dest.exists():
                    bad.append(f"{where}: link to {target}: no such file")
                elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                    bad.append(f"{where}: link to {target}: no heading #{anchor}")
            for inc in re.findall(r"\{\{#include ([^}\s]+)\}\}", line):
                if not (doc.parent / inc).resolve().exists():
                    bad.append(f"{where}: include {inc}: no such file")
            for p in PATH_RE.findall(line):
                if p.rstrip("/") not in repo and not ignored(p):
                    bad.append(f"{where}: `{p}`: no such file or folder in git")
    summary = ROOT / "docs/src/SUMMARY.md"
    listed = set(re.findall(r"\]\(([^)]+\.md)\)", summary.read_text()))
    for ch in sorted((ROOT / "docs/src").glob("*.md")):
        if ch.name != "SUMMARY.md" and ch.name not in listed:
            bad.append(f"docs/src/{ch.name}: not in docs/src/SUMMARY.md")
    for b in bad:
        print(f"check-docs: {b}", file=sys.stderr)
    print(f"check-docs: {len(docs)} files, {len(bad)} broken references")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
