"""What the benchmarks share: the venv's executables, CPU pinning and CPU time of a process,
and a revision of the package exported from git (``--baseline REV``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")


def executable(name: str) -> str:
    """A console script of this venv (``wmr``, ``sim_plant``, ...), or the one on PATH."""
    beside = Path(sys.executable).with_name(name)
    return str(beside) if beside.exists() else (shutil.which(name) or str(beside))


def pin_to_one_core() -> int:
    """Pin this process (and the processes it starts) to one CPU; that CPU's number."""
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far [s] (``/proc/PID/stat``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                          text=True).stdout.strip()


def export_tree(rev: str, dest: Path) -> tuple[str, Path]:
    """(short commit, folder) of the package at ``rev`` exported into ``dest`` with ``git
    archive``: run its code with ``PYTHONPATH=folder`` (it comes before the editable install)."""
    short = git("rev-parse", "--short", rev)
    dest.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", short, "wmr_control"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return short, dest
