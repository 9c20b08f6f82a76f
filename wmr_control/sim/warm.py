"""Every compiled block of the package loaded at once: ``python -m wmr_control.sim.warm``.

The set-up runs it (``tools/venv.sh`` after installing, ``colcon build`` after its install
step), so that a fresh clone's first ``wmr simulate`` or ``ros2 run wmr_control sim_plant``
finds a warm cache instead of compiling for ~10 s.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import re
from pathlib import Path

import wmr_control
from wmr_control.base.jit import load_blocks

BLOCK = re.compile(r"^@kernel\(", re.MULTILINE)  # a block's decorator, at a line's start


def block_modules() -> list[str]:
    """Every module of the package that defines a block (a line starts with ``@kernel(``)."""
    found = []
    for info in pkgutil.walk_packages(wmr_control.__path__, "wmr_control."):
        spec = importlib.util.find_spec(info.name)
        origin = spec.origin if spec is not None else None
        if origin and origin.endswith(".py") and BLOCK.search(Path(origin).read_text()):
            found.append(info.name)
    return found


def warm_cache() -> None:
    """Compile (or load from the cache) every block of the package."""
    for name in block_modules():
        importlib.import_module(name)
    load_blocks()


if __name__ == "__main__":
    warm_cache()
