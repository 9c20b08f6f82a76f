"""The suite in two passes (``./run-tests`` runs this after ``ruff``): every test but the real-time
ones on every core (pytest-xdist, each test file on one worker: its module fixtures built once),
then the tests marked ``realtime`` alone, in one process: their claims hold on a machine with one
core busy besides them, not with a second worker competing too.

Arguments go to both passes: ``-m EXPR`` (or ``-mEXPR``) becomes ``-m "(EXPR) and not
realtime"`` and ``-m "(EXPR) and realtime"``; ``--junitxml=FILE`` (or ``--junit-xml``) writes
FILE and, for the second pass, FILE with ``.realtime`` before its suffix; ``-n``/``--dist`` set
the first pass's workers and distribution and are left out of the second. A pass that selects
no test is not a failure; an interrupted first pass (Ctrl-C: pytest's status 2) ends the run.
Ctrl-C reaches pytest, which stops its tests as usual; SIGTERM is passed on to it.
``WMR_TEST_WORKERS``: the first pass's workers (default ``auto``: one per core); ``0``: one plain
pytest run with the arguments as given.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

NO_TESTS = 5  # pytest's exit status when nothing was selected
INTERRUPTED = 2

# the options read here, by key; each takes a value (the next argument, or after "=")
OPTIONS = {"marks": ("-m",), "junit": ("--junitxml", "--junit-xml"),
           "workers": ("-n", "--numprocesses"), "dist": ("--dist",)}


def split(args: list[str]) -> tuple[list[str], dict[str, str]]:
    """(the other arguments, ``{"marks", "junit", "workers", "dist"}`` as given)."""
    rest: list[str] = []
    found: dict[str, str] = {}
    it = iter(args)
    for a in it:
        for key, names in OPTIONS.items():
            name = next((n for n in names if a == n or a.startswith(n + "=")
                         or (len(n) == 2 and a.startswith(n) and len(a) > 2)), None)
            if name is None:
                continue
            if a == name:
                value = next(it, None)
                if value is None:
                    raise SystemExit(f"run-tests: {name} needs a value")
            else:
                value = a[len(name):].removeprefix("=")
            found[key] = value
            break
        else:
            rest.append(a)
    return rest, found


def realtime_report(junit: str) -> str:
    """``F.xml`` -> ``F.realtime.xml`` (the suffix of the file name only)."""
    head, tail = os.path.split(junit)
    stem, suffix = os.path.splitext(tail)
    return os.path.join(head, f"{stem}.realtime{suffix}")


def run(args: list[str]) -> int:
    """pytest with ``args``; Ctrl-C goes to it (the same process group) and it decides how to
    stop, SIGTERM is passed on; its exit status."""
    child = subprocess.Popen([sys.executable, "-m", "pytest", *args])
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: child.send_signal(signal.SIGTERM))
    try:
        return child.wait()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def main(args: list[str]) -> int:
    workers = os.environ.get("WMR_TEST_WORKERS", "auto")
    if workers == "0":
        return run(args)
    rest, found = split(args)
    both = f"({found['marks']}) and " if "marks" in found else ""
    first = ["-n", found.get("workers", workers), "--dist", found.get("dist", "loadfile"),
             "-m", f"{both}not realtime", *rest]
    second = ["-p", "no:xdist", "-m", f"{both}realtime", *rest]
    if "junit" in found:
        first.append(f"--junitxml={found['junit']}")
        second.append(f"--junitxml={realtime_report(found['junit'])}")
    status = run(first)
    if status == INTERRUPTED:
        return status
    statuses = [status, run(second)]
    failed = [s for s in statuses if s not in (0, NO_TESTS)]
    if failed:
        return failed[0]
    return NO_TESTS if statuses == [NO_TESTS, NO_TESTS] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
