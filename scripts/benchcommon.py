"""Helpers shared by the benchmark scripts: the machine description and the table writer."""
import os, platform, subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def machine():
    """CPU model, core count and kernel, for the table header."""
    cpu = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def replace_block(path, begin, end, block):
    """Writes `block` between the markers in `path` (appending markers and block if absent)."""
    path = Path(path)
    text = path.read_text() if path.exists() else f"# Benchmarks\n\n{begin}\n{end}\n"
    if begin in text and end in text:
        text = text[: text.index(begin)] + block + text[text.index(end) + len(end):]
    else:
        text += "\n" + block + "\n"
    path.write_text(text)


def commit():
    """Short hash of HEAD, and whether tracked files differ from it (the binary built from them)."""
    git = lambda *a: subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    head = git("rev-parse", "--short=12", "HEAD") or "unknown"
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return f"`{head}`" + (" (with uncommitted changes to tracked files)" if dirty else "")
