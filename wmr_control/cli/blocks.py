"""``python -m wmr_control.cli.blocks``: compile every block of the package ahead of time into
its extension module (``sim.warm.build_ahead_of_time``; the venv's set-up runs it whenever the
modules blocks read changed). Exit 0 when built; 1, with the reason on one line, where it could
not be (no C compiler, no ``numba.pycc``): numba's JIT then compiles the blocks as they run, as
before; 3 where the sources changed during the build (nothing kept: build again)."""

from __future__ import annotations

import os
import sys

from wmr_control.base import ahead


def main() -> int:
    os.environ[ahead.AHEAD_ENV] = "0"  # this process compiles with numba's JIT
    from wmr_control.sim.warm import StaleBuild, build_ahead_of_time

    try:
        path = build_ahead_of_time()
    except StaleBuild as exc:
        print(f"wmr: the blocks were not compiled ahead of time: {exc}", file=sys.stderr)
        return 3
    except Exception as exc:  # noqa: BLE001 - whatever stopped it, numba's JIT still works
        print(f"wmr: the blocks were not compiled ahead of time ({type(exc).__name__}: {exc});"
              " numba compiles them as they run", file=sys.stderr)
        return 1
    print(f"wmr: blocks compiled ahead of time into {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
