"""Every compiled block of the package loaded at once (``python -m wmr_control.sim.warm``), or
compiled ahead of time into one extension module (:func:`build_ahead_of_time`, ``python -m
wmr_control.cli.blocks``).

The set-up runs one of them: ``colcon build`` the first after its install step, ``tools/venv.sh``
the second (which warms numba's cache on the way), so that a fresh clone's first ``wmr simulate``
or ``ros2 run wmr_control sim_plant`` finds a warm cache instead of compiling for ~10 s, and a
``wmr simulate`` in the venv does not import numba at all (:mod:`wmr_control.base.ahead`).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import pkgutil
import tempfile
import warnings
from pathlib import Path

import wmr_control
from wmr_control.base import ahead, jit
from wmr_control.base.jit import load_blocks


def block_modules() -> list[str]:
    """Every module of the package that defines a block (a line starts with ``@kernel(``)."""
    found = []
    for info in pkgutil.walk_packages(wmr_control.__path__, "wmr_control."):
        spec = importlib.util.find_spec(info.name)
        origin = spec.origin if spec is not None else None
        if origin and origin.endswith(".py") and ahead.BLOCK_LINE.search(
                Path(origin).read_bytes()):
            found.append(info.name)
    return found


def warm_cache() -> None:
    """Compile (or load from the cache) every block of the package."""
    for name in block_modules():
        importlib.import_module(name)
    load_blocks()


class StaleBuild(RuntimeError):
    """The sources changed while the module was being built: it is not kept."""


def build_ahead_of_time(folder: str = ahead.PACKAGE_ROOT) -> Path:
    """Compile every block of the package into ``<folder>/_blocks_<digest>`` (numba's ``pycc``,
    for the architecture's generic processor), each block an entry point named
    :func:`ahead.entry_name` with the signature numba gives it; the modules built before from
    other sources are removed. The name is the digest of the sources read before anything is
    imported; if they changed by the end, nothing is kept (:class:`StaleBuild`). Needs numba's
    JIT for the blocks (their types, their callees): run in a process that has not used the
    ahead-of-time module (``WMR_CONTROL_AOT=0``)."""
    if ahead.ahead_module() is not None:
        raise RuntimeError(f"build_ahead_of_time needs {ahead.AHEAD_ENV}=0 (this process runs "
                           "the blocks from the module it would rebuild)")
    before = ahead.source_digest(folder)  # what the module will be named for, read first
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's pending deprecation
        from numba.pycc import CC
    for name in block_modules():
        importlib.import_module(name)
    blocks = [b for b in jit._pending if ahead.entry_name(b.fn) is not None]
    load_blocks()
    name = ahead.ahead_module_name(before)
    with tempfile.TemporaryDirectory(prefix="wmr_blocks-") as tmp:
        cc = CC(name)
        cc.output_dir = tmp
        # for any x86-64 (or whatever the machine's architecture): a checkout shared between
        # machines must not meet an instruction its processor lacks; the numbers are numba's
        # JIT's all the same (no fast-math: no contraction or reordering), and the speed
        # within 4 % of the host's own (bench/waits.py's sweep)
        cc.target_cpu = ""
        cc.verbose = False
        for block in blocks:
            dispatcher = block.dispatcher
            cc.export(ahead.entry_name(block.fn), dispatcher.nopython_signatures[0])(block.fn)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cc.compile()
        if ahead.source_digest(folder) != before:  # an edit saved while this compiled
            raise StaleBuild("the package's sources changed during the build: built again at "
                             "the next set-up")
        (built,) = Path(tmp).glob(f"{name}.*")
        for old in Path(folder).glob(f"{ahead.AHEAD_PREFIX}*"):
            if old.name != built.name:
                old.unlink()
        target = Path(folder) / built.name
        staged = Path(folder) / f".{built.name}.{os.getpid()}"
        staged.write_bytes(built.read_bytes())  # then renamed: whole or not at all
        staged.chmod(0o755)
        os.replace(staged, target)
    return target


if __name__ == "__main__":
    warm_cache()
