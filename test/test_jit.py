"""The compiled blocks (wmr_control/base/jit.py): their one load step, CPython's math where
numba's differs, a damaged cache, and the kernel cache's last fallback. The processes these
tests start run on numba's JIT (``WMR_CONTROL_AOT=0``): the module compiled ahead of time has
its own tests (test_ahead.py)."""

import math
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from wmr_control.base import jit
from wmr_control.base.stop import held_stops


def test_hypot_is_cpythons_to_the_last_bit():
    rng = np.random.default_rng(7)
    wide = rng.normal(size=(20000, 2)) * 10.0 ** rng.integers(-300, 300, size=(20000, 2))
    edges = [(0.0, 5e-324), (1e-310, 3e-312), (0.0, 0.0), (-3.0, 4.0), (1e308, 1e308),
             (math.inf, math.nan), (math.nan, 1.0), (-math.inf, 2.0)]
    for x, y in [*rng.normal(size=(20000, 2)).tolist(), *wide.tolist(), *edges]:
        got, expected = jit.hypot(x, y), math.hypot(x, y)
        assert got == expected or (math.isnan(got) and math.isnan(expected)), (x, y)


def test_remainder_is_cpythons_except_that_infinity_gives_nan():
    rng = np.random.default_rng(8)
    values = (rng.normal(size=20000) * 10.0 ** rng.integers(-5, 20, size=20000)).tolist()
    for x in [*values, math.pi, -math.pi, 3 * math.pi, -5 * math.pi, 0.0, -0.0]:
        got, expected = jit.remainder(x, math.tau), math.remainder(x, math.tau)
        assert got == expected and math.copysign(1, got) == math.copysign(1, expected), x
    assert math.isnan(jit.remainder(math.inf, math.tau))  # math.remainder raises
    assert math.isnan(jit.remainder(math.nan, math.tau))


def test_a_kernel_without_any_writable_cache_uses_one_of_its_own(monkeypatch, tmp_path):
    """Neither the package's __pycache__ nor the user's cache writable: numba finds no cache
    locator; the kernel then caches under the temporary directory, per user, through numba's
    documented NUMBA_CACHE_DIR (nothing of numba's is assigned)."""
    monkeypatch.setattr(jit.tempfile, "tempdir", str(tmp_path))
    monkeypatch.setenv("NUMBA_CACHE_DIR", "")  # undone after the test, as it was
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    reloaded = []
    monkeypatch.setattr(numba.core.config, "reload_config", lambda: reloaded.append(
        os.environ["NUMBA_CACHE_DIR"]))
    seen = []

    def njit(signature, **options):
        def decorate(fn):
            if not os.environ.get("NUMBA_CACHE_DIR"):
                raise RuntimeError("cannot cache function 'f': no locator available for file "
                                   "'/ro/f.py'")
            seen.append((signature, os.environ["NUMBA_CACHE_DIR"]))
            return fn
        return decorate
    monkeypatch.setattr(numba, "njit", njit)

    def f():
        return 1

    assert jit.compile_kernel(f, "()") is f
    usual = str(tmp_path / f"wmr_control-numba-{os.getuid()}")
    assert seen == [("()", usual)] and reloaded == [usual]
    assert (tmp_path / f"wmr_control-numba-{os.getuid()}").is_dir()


def test_other_errors_of_the_compiler_are_not_hidden(monkeypatch):
    def njit(signature, **options):
        def decorate(fn):
            raise RuntimeError("something else")
        return decorate
    monkeypatch.setattr(numba, "njit", njit)
    with pytest.raises(RuntimeError, match="something else"):
        jit.compile_kernel(lambda: 1, "()")


def test_no_assignment_to_numba_anywhere_in_the_package():
    """The blocks use numba's documented means only: nothing of numba's is replaced."""
    import ast
    import pathlib

    root = pathlib.Path(jit.__file__).parents[1]
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            targets = getattr(node, "targets", None) or [getattr(node, "target", None)]
            for target in targets:
                if not isinstance(target, ast.Attribute):
                    continue  # a plain name: nobody's attribute
                while isinstance(target, ast.Attribute):
                    target = target.value
                assert not (isinstance(target, ast.Name) and target.id in ("numba", "caching",
                            "dispatcher", "config")), f"{path}:{node.lineno} assigns to numba"
        assert "setattr(numba" not in path.read_text(), path


JIT_ONLY = {**os.environ, "WMR_CONTROL_AOT": "0"}


def printed_by(code: str) -> list[str]:
    """The words ``code`` prints when run in a fresh interpreter on numba's JIT."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env=JIT_ONLY).stdout.split()


def test_a_process_that_runs_no_block_does_not_import_numba():
    """Importing the package (every kernel defined) leaves numba out until a block runs; the
    block that runs loads alone (its dispatcher wherever the package holds it), the others
    when they run or at load_blocks."""
    code = ("import sys, wmr_control.cli.main, wmr_control.nodes.sim_plant\n"
            "print('numba' in sys.modules)\n"
            "from wmr_control.base import jit\n"
            "from wmr_control.control import fbl\n"
            "from wmr_control.model import odometry, plant\n"
            "from wmr_control.sim import loop\n"
            "plant.wrap_angle(4.0)\n"
            "print('numba' in sys.modules)\n"
            "print(type(odometry.wrap_angle).__name__, type(loop.fbl_kernel).__name__)\n"
            "jit.load_blocks()\n"
            "print(type(loop.fbl_kernel).__name__, type(fbl.hypot).__name__)\n")
    out = printed_by(code)
    assert out == ["False", "True", "CPUDispatcher", "Block", "CPUDispatcher", "CPUDispatcher"]


def test_a_block_loaded_alone_compiles_with_its_callees_loaded_as_numba_types_them(tmp_path):
    """Without a cache, a block called before load_blocks compiles; its callees (still Blocks
    in their modules) load as numba asks for their types, and the answer is the callee's."""
    (tmp_path / "pair.py").write_text(
        "from wmr_control.base.jit import kernel\n"
        "@kernel('(f8,)')\n"
        "def outer(x):\n"
        "    return inner(x) + 1.0\n"
        "@kernel('(f8,)', inline=True)\n"
        "def inner(x):\n"
        "    return 2.0 * x\n"
        "@kernel('(f8,)')\n"
        "def unused(x):\n"
        "    return x\n")
    code = ("import pair\n"
            "print(pair.outer(3.0), type(pair.inner).__name__, type(pair.unused).__name__)\n")
    env = {**JIT_ONLY, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path]),
           "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120, check=True).stdout.split()
    assert out == ["7.0", "CPUDispatcher", "Block"]


def test_the_load_step_compiles_every_block_for_its_signature_and_nothing_later():
    """After load_blocks (each node calls it as it is built, the set-up through sim.warm) every
    block has its machine code for its one signature, and no call compiles another (numba's
    eager compilation: compiling is disabled after it)."""
    code = ("from wmr_control.control import fbl, pid\n"
            "from wmr_control.model import plant\n"
            "from wmr_control.paths import clock, reference\n"
            "from wmr_control.base.jit import load_blocks\n"
            "load_blocks()\n"
            "mods = (fbl, pid, plant, clock, reference)\n"
            "ks = [k for m in mods for k in vars(m).values() if hasattr(k, 'signatures')]\n"
            "print(len(ks) > 30, all(len(k.signatures) == 1 for k in ks))\n"
            "for name in reference.PATHS:  # the carrot may follow any path\n"
            "    reference.make_path(name).sample(0.7)\n"
            "plant.wrap_angle(4)  # an int: converted, not compiled again\n"
            "print(all(len(k.signatures) == 1 for k in ks))\n")
    out = printed_by(code)
    assert out == ["True", "True", "True"]


def test_a_planted_fallback_cache_directory_is_not_used(monkeypatch, tmp_path):
    """numba unpickles what the cache holds: a directory under the shared temporary directory
    that is open to others (or not this user's) is refused for a fresh private one."""
    monkeypatch.setattr(jit.tempfile, "tempdir", str(tmp_path))
    usual = tmp_path / f"wmr_control-numba-{os.getuid()}"
    assert jit._fallback_cache_dir() == str(usual)  # created, 0700
    assert usual.stat().st_mode & 0o777 == 0o700
    usual.chmod(0o777)  # as another user's planted one would be
    other = jit._fallback_cache_dir()
    assert other != str(usual) and os.stat(other).st_mode & 0o777 == 0o700


KERNEL_MODULE = '''
from wmr_control.base.jit import kernel

@kernel("(f8,)")
def twice(x: float) -> float:
    return 2.0 * x

print(twice(21.0))
'''


def test_a_damaged_cache_file_is_compiled_again(tmp_path):
    """A cache file cut short (a full disk, a kill mid-write) is a miss with a warning naming
    it, and is rewritten: numba alone raised an UnpicklingError at every later run."""
    (tmp_path / "blocks.py").write_text(KERNEL_MODULE)
    env = {**JIT_ONLY, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}

    def run() -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", "import blocks"], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=120)

    first = run()
    assert first.returncode == 0 and first.stdout.strip() == "42.0", first.stderr
    (data,) = (tmp_path / "__pycache__").glob("blocks.twice-*.nbc")
    data.write_bytes(data.read_bytes()[:40])
    damaged = run()
    assert damaged.returncode == 0 and damaged.stdout.strip() == "42.0", damaged.stderr
    assert f"damaged numba cache file {data}" in damaged.stderr
    again = run()
    assert again.returncode == 0 and "damaged" not in again.stderr  # rewritten


def test_a_stop_during_a_compile_is_delivered_when_it_ends():
    """LLVM calls back into Python while it compiles or loads a block, and a KeyboardInterrupt
    raised in such a callback is dropped: a Ctrl-C is held until the compile ends."""
    import signal

    reached_the_end = False
    with pytest.raises(KeyboardInterrupt):
        with held_stops():
            signal.raise_signal(signal.SIGINT)
            reached_the_end = True
    assert reached_the_end
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_the_cache_is_dropped_when_any_module_a_block_can_read_changes(tmp_path):
    """numba checks a cached block against its own file only (the compiled loop inlines
    fbl_kernel from fbl.py; fbl.py freezes an AsPrinted flag of base/as_printed.py): any change
    to a module of the core layers drops the package's cache; a node's module does not."""
    for rel, text in (("sim/law.py", "@kernel('(f8,)')\ndef f(x): return x\n"),
                      ("base/flags.py", "FLAG = 1\n"), ("nodes/node.py", "x = 1\n")):
        (tmp_path / rel).parent.mkdir(exist_ok=True)
        (tmp_path / rel).write_text(text)
    cache = tmp_path / "sim" / "__pycache__"
    cache.mkdir()

    def plant_cache() -> list:
        files = [cache / "law.f-1.py311.nbi", cache / "law.f-1.py311.1.nbc"]
        for f in files:
            f.write_bytes(b"old machine code")
        return files

    files = plant_cache()
    jit._drop_stale_cache(str(tmp_path))  # no stamp yet: whatever was there may be stale
    assert not any(f.exists() for f in files)
    files = plant_cache()
    jit._drop_stale_cache(str(tmp_path))
    assert all(f.exists() for f in files)  # nothing changed: kept
    (tmp_path / "nodes" / "node.py").write_text("x = 2\n")  # above the core: no block reads it
    jit._drop_stale_cache(str(tmp_path))
    assert all(f.exists() for f in files)
    (tmp_path / "base" / "flags.py").write_text("FLAG = 2\n")  # no block in it, but read
    jit._drop_stale_cache(str(tmp_path))
    assert not any(f.exists() for f in files)
    files = plant_cache()
    jit._drop_stale_cache(str(tmp_path))
    (tmp_path / "sim" / "law.py").write_text("@kernel('(f8,)')\ndef f(x): return 2 * x\n")
    jit._drop_stale_cache(str(tmp_path))
    assert not any(f.exists() for f in files)


def test_a_runs_wall_time_holds_no_block_load():
    """A run loads the blocks it calls before its clock starts (a block loads at its first
    call): its wall time, and the real-time factor wmr simulate prints, are the run's, also on
    a cold cache. Checked in a fresh process, on the compiled loop and step by step."""
    code = ("import time\n"
            "from wmr_control.base import jit\n"
            "from wmr_control.paths.reference import make_path\n"
            "from wmr_control.sim import loop\n"
            "from wmr_control.sim.config import loop_config\n"
            "state = {'timing': False, 'loads': []}\n"
            "class Clock:\n"
            "    @staticmethod\n"
            "    def perf_counter():\n"
            "        state['timing'] = not state['timing']\n"
            "        return time.perf_counter()\n"
            "loop.time = Clock\n"
            "compile_kernel = jit.compile_kernel\n"
            "def traced(fn, *args):\n"
            "    if state['timing']:\n"
            "        state['loads'].append(fn.__name__)\n"
            "    return compile_kernel(fn, *args)\n"
            "jit.compile_kernel = traced\n"
            "for controller in ('fbl', 'kanayama'):\n"
            "    loop.run_closed_loop(make_path('circle'), loop_config({}, controller=controller),"
            " 0.2)\n"
            "loop.run_open_loop(loop_config({}), 1.0, 1.0, 0.2)\n"
            "print(state['loads'], state['timing'])\n")
    assert printed_by(code) == ["[]", "False"]
