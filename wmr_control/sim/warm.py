"""Every compiled block of the package loaded at once: ``python -m wmr_control.sim.warm``.

The set-up runs it (``tools/venv.sh`` after installing, ``colcon build`` after its install
step), so that a fresh clone's first ``wmr simulate`` or ``ros2 run wmr_control sim_plant``
finds a warm cache instead of compiling for ~10 s; the sweep pool's fork server runs it before
it forks its workers.
"""

from __future__ import annotations

import wmr_control.control.fbl
import wmr_control.control.pid
import wmr_control.model.odometry
import wmr_control.model.plant
import wmr_control.paths.clock
import wmr_control.paths.reference
import wmr_control.sim.loop  # noqa: F401 - each module defines blocks
from wmr_control.base.jit import load_blocks


def warm_cache() -> None:
    """Compile (or load from the cache) every block of the package."""
    load_blocks()


if __name__ == "__main__":
    warm_cache()
