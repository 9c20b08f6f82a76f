"""The suite in two passes (``./run-tests`` runs this after ``ruff``): every test but the real-time
ones on every core (pytest-xdist, each test file on one worker: its module fixtures built once),
then the tests marked ``realtime`` alone, in one process: their claims hold on a machine with one
core busy besides them, not with a second worker competing too.

Arguments go to both passes: ``-m EXPR`` becomes ``-m "(EXPR) and not realtime"`` and
``-m "(EXPR) and realtime"``; ``--junitxml=FILE`` writes FILE and, for the second pass,
``FILE`` with ``.realtime`` before its suffix. A pass that selects no test is not a failure.
``WMR_TEST_WORKERS``: the first pass's workers (default ``auto``: one per core); ``0``: one plain
pytest run with the arguments as given.
"""

from __future__ import annotations

import os
import subprocess
import sys

NO_TESTS = 5  # pytest's exit status when nothing was selected


def split(args: list[str]) -> tuple[list[str], str | None, str | None]:
    """(the other arguments, the ``-m`` expression, the ``--junitxml`` file)."""
    rest: list[str] = []
    marks = junit = None
    it = iter(args)
    for a in it:
        if a == "-m":
            marks = next(it, "")
        elif a.startswith("--junitxml="):
            junit = a.split("=", 1)[1]
        elif a == "--junitxml":
            junit = next(it, "")
        else:
            rest.append(a)
    return rest, marks, junit


def run(args: list[str]) -> int:
    return subprocess.call([sys.executable, "-m", "pytest", *args])


def main(args: list[str]) -> int:
    workers = os.environ.get("WMR_TEST_WORKERS", "auto")
    if workers == "0":
        return run(args)
    rest, marks, junit = split(args)
    both = f"({marks}) and " if marks else ""
    first = ["-n", workers, "--dist", "loadfile", "-m", f"{both}not realtime", *rest]
    second = ["-p", "no:xdist", "-m", f"{both}realtime", *rest]
    if junit:
        stem, dot, suffix = junit.rpartition(".")
        first.append(f"--junitxml={junit}")
        second.append(f"--junitxml={stem}.realtime.{suffix}" if dot else f"{junit}.realtime")
    statuses = [run(first), run(second)]
    failed = [s for s in statuses if s not in (0, NO_TESTS)]
    if failed:
        return failed[0]
    return NO_TESTS if statuses == [NO_TESTS, NO_TESTS] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
