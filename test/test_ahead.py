"""The blocks compiled ahead of time (wmr_control/base/ahead.py, built by wmr_control.sim.warm):
the set-up's module for these sources, the same numbers as numba's JIT bit for bit, the argument
checks numba's dispatcher makes, and a plain run that imports neither numba nor scipy."""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wmr_control.base import ahead

ROOT = Path(__file__).resolve().parents[1]
BUILD = "python -m wmr_control.cli.blocks builds it (as the set-up, tools/venv.sh, does)"


def run_python(code: str, aot: bool, **env: str) -> str:
    environment = {**os.environ, ahead.AHEAD_ENV: "1" if aot else "0", **env}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env=environment, timeout=300).stdout


def test_the_set_up_built_the_module_for_these_sources_with_every_block():
    module = ahead.ahead_module()
    assert module is not None, f"no module for these sources: {BUILD}"
    assert module.__name__ == f"wmr_control.{ahead.ahead_module_name(ahead.package_digest())}"
    code = ("import json\n"
            "from wmr_control.sim import warm\n"
            "from wmr_control.base import ahead, jit\n"
            "import importlib\n"
            "for name in warm.block_modules():\n"
            "    importlib.import_module(name)\n"
            "print(json.dumps([ahead.entry_name(b.fn) for b in jit._pending]))\n")
    names = json.loads(run_python(code, aot=False))
    assert len(names) > 60 and None not in names
    # the bash digest of the set-up names the same module (test below); no other is kept
    assert [p.name for p in (ROOT / "wmr_control").glob(f"{ahead.AHEAD_PREFIX}*")] == [
        Path(module.__file__).name]
    assert [n for n in names if not hasattr(module, n)] == []


def test_the_set_up_computes_the_same_digest_in_bash():
    """tools/venv_setup.sh decides whether to build from a digest of its own (bash, no Python
    start per `./wmr`): it must name the module this process looks for."""
    out = subprocess.run(["bash", str(ROOT / "tools" / "venv_setup.sh"), str(ROOT),
                          "--blocks-digest"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ahead.package_digest()[:16]


def test_the_digest_covers_every_module_of_the_core_layers(tmp_path):
    """A block reads its own module and those it imports (numba freezes their globals into the
    machine code): the digest covers the package's __init__ and the core layers, whatever they
    hold, and not the layers above them."""
    for rel in ("__init__.py", "sim/law.py", "base/flags.py", "nodes/node.py", "cli/main.py",
                "base/__pycache__/stale.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(f"# {rel}\n")
    (tmp_path / "sim" / ".#law.py").symlink_to("user@host.1234")  # an editor's lock file
    (tmp_path / "sim" / "not-a-module.py").write_text("x = 1\n")
    (tmp_path / "base" / "linked.py").symlink_to(tmp_path / "base" / "flags.py")
    before = ahead.source_digest(str(tmp_path))
    for rel in ("nodes/node.py", "cli/main.py", "base/__pycache__/stale.py"):
        (tmp_path / rel).write_text("changed\n")
        assert ahead.source_digest(str(tmp_path)) == before, rel
    expected = hashlib.sha256()
    for rel in ("__init__.py", "base/flags.py", "sim/law.py"):
        expected.update(rel.encode() + b"\0" + (tmp_path / rel).read_bytes())
    assert before == expected.hexdigest()
    for rel in ("__init__.py", "base/flags.py", "sim/law.py"):
        (tmp_path / rel).write_text("changed\n")
        assert ahead.source_digest(str(tmp_path)) != before, rel
        before = ahead.source_digest(str(tmp_path))


def test_every_module_a_block_reads_is_in_the_digest():
    """What makes the digest enough: importing every module that defines blocks imports no
    module of the package outside the core layers (a constant a block reads from elsewhere
    would change its machine code unseen)."""
    package = ROOT / "wmr_control"
    modules = sorted(".".join(("wmr_control", *p.relative_to(package).with_suffix("").parts))
                     for p in package.rglob("*.py") if ahead.BLOCK_LINE.search(p.read_bytes()))
    assert len(modules) >= 9
    code = ("import sys, importlib\n"
            f"for name in {modules!r}:\n"
            "    importlib.import_module(name)\n"
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('wmr_control.'))))\n")
    loaded = run_python(code, aot=False).split()
    assert any(m.startswith("wmr_control.sim.") for m in loaded)
    outside = [m for m in loaded if m.split(".")[1] not in ahead.CORE_LAYERS
               and not m.startswith("wmr_control._blocks_")]
    assert outside == []


def test_the_set_ups_digest_reads_the_same_files(tmp_path):
    """The bash digest of a tree with an editor's lock file, a file no module could be and a
    link equals the Python one (the lock file stopped every command, and the set-up)."""
    package = tmp_path / "wmr_control"
    for rel in ("__init__.py", "sim/law.py", "base/flags.py", "nodes/node.py"):
        (package / rel).parent.mkdir(parents=True, exist_ok=True)
        (package / rel).write_text(f"# {rel}\n")
    (package / "sim" / ".#law.py").symlink_to("user@host.1234")
    (package / "sim" / "not-a-module.py").write_text("x = 1\n")
    (package / "base" / "linked.py").symlink_to(package / "base" / "flags.py")
    for name in ("requirements.txt", "setup.py"):
        (tmp_path / name).write_text("")
    out = subprocess.run(["bash", str(ROOT / "tools" / "venv_setup.sh"), str(tmp_path),
                          "--blocks-digest"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ahead.source_digest(str(package))[:16]


def test_a_damaged_module_leaves_the_blocks_to_numba_with_a_warning(tmp_path):
    """A module file cut short or garbage under the name the sources give: a warning naming
    it, numba's JIT runs the blocks (it was an ImportError traceback from every command)."""
    import importlib.machinery

    name = "_blocks_0123456789abcdef"
    built = Path(next(iter((ROOT / "wmr_control").glob(f"{ahead.AHEAD_PREFIX}*"))))
    whole = built.read_bytes()
    for damaged in (b"garbage", b"", b"\x7fELF" + bytes(100), whole[:len(whole) // 2],
                    whole[:-1]):
        target = tmp_path / (name + importlib.machinery.EXTENSION_SUFFIXES[0])
        target.write_bytes(damaged)
        with pytest.warns(UserWarning, match="cannot be loaded|damaged"):
            assert ahead._load(str(tmp_path), name) is None


def test_a_module_built_from_other_sources_is_not_used(monkeypatch):
    monkeypatch.setattr(ahead, "_ahead_looked", False)
    monkeypatch.setattr(ahead, "_ahead", None)
    monkeypatch.setattr(ahead, "_digest", "0" * 64)  # an edit since the build
    assert ahead.ahead_module() is None
    monkeypatch.setattr(ahead, "_ahead_looked", False)
    monkeypatch.setattr(ahead, "_digest", None)
    monkeypatch.setenv(ahead.AHEAD_ENV, "0")
    assert ahead.ahead_module() is None


RUNS = """
import hashlib, json
import numpy as np
from wmr_control.model.contact import parse_surface
from wmr_control.paths.reference import make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop, run_metrics, run_open_loop
from wmr_control.model.plant import DynamicPlant
from wmr_control.model.robot import RobotParams

def digest(result):
    h = hashlib.sha256()
    for name, column in result.series.items():
        h.update(name.encode() + np.ascontiguousarray(column).tobytes())
    return h.hexdigest()

out = {}
cases = {
    "fbl_mixed": ("mixed", {}, {}, 20.0),
    "fbl_lemniscate_gains": ("lemniscate", {"fbl.k_l": -30.0, "fbl.rho": 0.1}, {}, 30.0),
    "slip_patch": ("lemniscate", {"contact.model": 1},
                   {"surface": parse_surface("friction=0.2 x=0.5:1.5")}, 10.0),
    "kinematic": ("circle", {}, {"plant": "kinematic"}, 10.0),
    "kanayama": ("mixed", {}, {"controller": "kanayama"}, 10.0),
    "wheel_odom": ("line", {"contact.model": 1}, {"feedback": "wheel_odom"}, 8.0),
}
for name, (path, values, kw, duration) in cases.items():
    config = loop_config(values, **kw)
    result = run_closed_loop(make_path(path), config, duration)
    metrics = run_metrics(result.series, config)
    out[name] = [digest(result), json.dumps(metrics, sort_keys=True), repr(result.energy_j)]
config = loop_config({})
result = run_open_loop(config, 12.0, -7.0, 3.0)
out["open_loop"] = [digest(result), repr(result.energy_j)]
plant = DynamicPlant(RobotParams(), 0.001)
for k in range(500):
    plant.step(30.0 * np.sin(k / 50.0), 20.0)
s = plant.state
out["plant"] = repr((s.pose, s.motor_speed_r, s.motor_speed_l, s.current_r, s.current_l,
                     plant.energy))
print(json.dumps(out))
"""


def test_the_module_gives_numbas_numbers_bit_for_bit():
    """The same runs (the compiled loop, wheels that slip on a patch, the kinematic plant, a
    baseline law step by step, wheel-odometry feedback, open loop, the plant stepped from
    Python) on the module and on numba's JIT: every sample, metric and energy identical."""
    on_module = json.loads(run_python(RUNS, aot=True))
    on_jit = json.loads(run_python(RUNS, aot=False))
    assert on_module.keys() == on_jit.keys()
    for name in on_jit:
        assert on_module[name] == on_jit[name], name


CHECKS = """
import json, sys
import numpy as np
from wmr_control.base import jit
from wmr_control.model import plant
class Sub(np.ndarray):
    pass
ro = np.zeros(20)
ro.flags.writeable = False
arrays = {"int64": np.zeros(20, dtype=np.int64), "strided": np.zeros(40)[::2],
          "list": [0.0] * 20, "2d": np.zeros((2, 10)), "float32": np.zeros(20, np.float32),
          "big_endian": np.zeros(20, dtype=">f8"), "read_only": ro, "none": None,
          "good": np.zeros(20), "subclass": np.zeros(20).view(Sub), "nan": np.full(20, np.nan),
          "masked": np.ma.masked_array(np.zeros(20)), "reversed": np.zeros(20)[::-1],
          "unaligned": np.frombuffer(bytearray(np.zeros(21).tobytes()), dtype=np.float64,
                                     count=20, offset=1),
          "zero_size": np.zeros(0), "fortran_2d": np.asfortranarray(np.zeros((2, 10)))}
scalars = {"int": (3, 4), "bool": (True, 4.0), "float32": (np.float32(3.0), 4.0),
           "int64": (np.int64(3), 4), "str": ("a", 1.0), "complex": (1 + 2j, 1.0),
           "none": (None, 1.0), "array": (np.zeros(1), 1.0), "too_few": (1.0,),
           "too_many": (1.0, 2.0, 3.0), "timedelta": (np.timedelta64(-3), 1.0),
           "longdouble": (np.longdouble(3.0), 4.0), "float16": (np.float16(3.0), 4.0),
           "uint64": (np.uint64(3), 4), "huge_int": (2 ** 70, 1.0)}
def outcome(f, *args):
    try:
        return repr(f(*args))
    except Exception as exc:  # the type only: the words differ
        return type(exc).__name__
out = {"array:" + k: outcome(plant.state_finite, a) for k, a in arrays.items()}
out.update({"scalar:" + k: outcome(jit.hypot, *a) for k, a in scalars.items()})
out["i8 from 1.7"] = outcome(plant._row, np.zeros((4, 4)), 1.7, *[1.0] * 8)
out["b1 from 1.5"] = outcome(plant._mode, 1.5, 0, 0, 0)
out["b1 from timedelta"] = outcome(plant._mode, np.timedelta64(1), 0, 0, 0)
out["numba"] = "numba" in sys.modules
print(json.dumps(out))
"""


def test_arguments_numbas_dispatcher_refuses_are_refused():
    """The module's entry points check nothing (an int64 vector would be read as float64, a
    list crashed the interpreter): in front of each, what numba's dispatcher refuses is a
    TypeError, and what it converts converts to the same result."""
    on_module = json.loads(run_python(CHECKS, aot=True))
    on_jit = json.loads(run_python(CHECKS, aot=False))
    assert on_module.pop("numba") is False and on_jit.pop("numba") is True
    assert on_module == on_jit
    refused = {k for k, v in on_jit.items() if v == "TypeError"}
    assert refused == {"array:int64", "array:strided", "array:list", "array:2d",
                       "array:float32", "array:big_endian", "array:read_only", "array:none",
                       "array:reversed", "array:fortran_2d", "array:unaligned", "scalar:str",
                       "scalar:complex", "scalar:none", "scalar:array", "scalar:too_few",
                       "scalar:too_many", "scalar:timedelta", "scalar:longdouble",
                       "b1 from timedelta"}


def test_the_nodes_load_step_on_the_module_imports_no_numba():
    code = ("import sys\n"
            "import wmr_control.nodes.sim_plant, wmr_control.nodes.fbl_controller\n"
            "import wmr_control.nodes.pid_controller, wmr_control.nodes.carrot\n"
            "from wmr_control.base import jit\n"
            "from wmr_control.sim import loop\n"
            "jit.load_blocks()\n"
            "print(type(loop.fbl_kernel).__name__, 'numba' in sys.modules)\n"
            "from wmr_control.analysis import nearest  # defined after the load step\n"
            "print(type(nearest.segment_distances).__name__, 'numba' in sys.modules)\n")
    assert run_python(code, aot=True).split() == ["Block", "False", "Block", "False"]


def test_a_block_outside_the_package_calling_the_packages_compiles_with_numba(tmp_path):
    """numba still compiles what the module lacks: a block of another module, whose callee is
    a block of the package (then loaded into numba too), gives numba's result."""
    (tmp_path / "outside.py").write_text(
        "from wmr_control.base.jit import hypot, kernel\n"
        "@kernel('(f8, f8)')\n"
        "def twice_hypot(x, y):\n"
        "    return 2.0 * hypot(x, y)\n")
    code = ("import sys, outside\n"
            "from wmr_control.base import jit\n"
            "print(outside.twice_hypot(3.0, 4.0), jit.hypot(6.0, 8.0), 'numba' in sys.modules)\n")
    out = run_python(code, aot=True, PYTHONPATH=os.pathsep.join([str(tmp_path), *sys.path]),
                     NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    assert out.split() == ["10.0", "10.0", "True"]


def test_a_plain_simulate_imports_neither_numba_scipy_matplotlib_rosbags_nor_dask(tmp_path):
    """`wmr simulate --json` runs the blocks from the module and the plant's hold from the memo
    (scipy only where a robot is new: the first run below)."""
    code = ("import sys\n"
            "import wmr_control.cli.main as cli\n"
            f"cli.main(['simulate', '--trajectory', 'mixed', '--duration', '3', '--quiet', "
            f"'--json', {str(tmp_path / 'm.json')!r}])\n"
            "print(' '.join(sorted(m for m in ('numba', 'scipy', 'matplotlib', 'rosbags', "
            "'dask') if m in sys.modules)) or 'none')\n")
    run_python(code, aot=True)  # the default robot's hold into the memo, if not there yet
    assert run_python(code, aot=True).splitlines()[-1] == "none"


def test_the_checks_read_each_signature_as_numba_does():
    """The build exports numba's own signature of each block, the checks in front read the
    signature's text: for every block of the package the two readings agree (a signature in
    another notation would leave its block on numba: none is)."""
    code = ("import json, importlib\n"
            "from wmr_control.sim import warm\n"
            "from wmr_control.base import jit\n"
            "for name in warm.block_modules():\n"
            "    importlib.import_module(name)\n"
            "blocks = list(jit._pending)\n"
            "jit.load_blocks()\n"
            "print(json.dumps({b.fn.__module__ + '.' + b.fn.__qualname__: [b.signature, [\n"
            "    [str(a.dtype), a.ndim, a.layout == 'C'] if hasattr(a, 'ndim') else\n"
            "    [str(a), 0, False] for a in b.dispatcher.nopython_signatures[0].args]]\n"
            "    for b in blocks}))\n")
    names = {"float64": "f8", "int64": "i8", "bool": "b1"}
    blocks = json.loads(run_python(code, aot=False))
    assert len(blocks) > 60
    for name, (signature, args) in blocks.items():
        spec = ahead.argument_types(signature)
        assert spec is not None, (name, signature)
        assert [(names[t], n, c) for t, n, c in args] == spec, name


def test_argument_types_reads_the_blocks_notation():
    assert ahead.argument_types("(f8[:, ::1], i8, b1, f8[::1], i8[:, :, ::1], f8[:])") == [
        ("f8", 2, True), ("i8", 0, False), ("b1", 0, False), ("f8", 1, True),
        ("i8", 3, True), ("f8", 1, False)]
    assert ahead.argument_types("(f8,)") == [("f8", 0, False)]
    assert ahead.argument_types("()") == []
    for other in ("f8(f8)", "(c16,)", "(f8[::1, :],)", "(unicode_type,)", "f8"):
        assert ahead.argument_types(other) is None, other


def test_hold_values_are_scipys_bit_for_bit_from_the_memo_too(tmp_path):
    from scipy.linalg import expm

    from wmr_control.model import zoh

    rng = np.random.default_rng(3)
    matrices = rng.normal(size=(5, 8, 8)) * 0.3
    fresh = zoh.exponentials(matrices, folder=str(tmp_path))
    (held,) = tmp_path.glob("*.bin")
    again = zoh.exponentials(matrices, folder=str(tmp_path))
    for j in range(len(matrices)):
        assert fresh[j].tobytes() == expm(matrices[j]).tobytes() == again[j].tobytes()
    held.write_bytes(held.read_bytes()[:100])  # cut short: computed and written again
    assert zoh.exponentials(matrices, folder=str(tmp_path)).tobytes() == fresh.tobytes()
    assert held.stat().st_size > 100
    other = zoh.exponentials(matrices[:2] * 2.0, folder=str(tmp_path))
    assert other[0].tobytes() == expm(matrices[0] * 2.0).tobytes()
    assert len(list(tmp_path.glob("*.bin"))) == 2


def test_the_hold_memo_keeps_the_newest_sets_and_works_without_a_folder(tmp_path, monkeypatch):
    from wmr_control.model import zoh

    monkeypatch.setattr(zoh, "MEMO_FILES", 3)
    for j in range(6):
        zoh.exponentials(np.full((1, 2, 2), 0.1 * j), folder=str(tmp_path))
    assert len(list(tmp_path.glob("*.bin"))) == 3
    blocked = tmp_path / "blocked"
    blocked.write_text("a file where the memo's folder would be")  # unwritable, even for root
    matrix = np.full((1, 2, 2), 0.5)
    from scipy.linalg import expm

    out = zoh.exponentials(matrix, folder=str(blocked / "zoh"))
    assert out[0].tobytes() == expm(matrix[0]).tobytes()
    assert blocked.read_text().startswith("a file")


def test_a_sweeps_runs_read_the_hold_memo_but_do_not_write_it(tmp_path):
    from scipy.linalg import expm

    from wmr_control.model import zoh

    held = np.full((1, 2, 2), 0.25)
    zoh.exponentials(held, folder=str(tmp_path))  # in the memo before the sweep
    with zoh.unwritten():  # as each of a sweep's tasks runs (sim.sweep._task)
        assert zoh.exponentials(held, folder=str(tmp_path)).tobytes() == expm(
            held[0]).tobytes()
        new = np.full((1, 2, 2), 0.75)
        assert zoh.exponentials(new, folder=str(tmp_path))[0].tobytes() == expm(
            new[0]).tobytes()
    assert len(list(tmp_path.glob("*.bin"))) == 1
    zoh.exponentials(new, folder=str(tmp_path))  # after it: written again
    assert len(list(tmp_path.glob("*.bin"))) == 2


def test_the_hold_memo_is_not_used_in_a_folder_others_may_write(tmp_path):
    """Another user could plant any physics in a folder open to them: such a folder is
    neither read nor written."""
    from wmr_control.model import zoh

    matrix = np.full((1, 2, 2), 0.5)
    zoh.exponentials(matrix, folder=str(tmp_path))
    (held,) = tmp_path.glob("*.bin")
    key = bytes.fromhex(held.stem)
    good = zoh._read(str(held), key, matrix.shape)
    planted = good * 1.001  # sealed as the memo seals: only the folder's owner tells
    held.write_bytes(zoh._sealed(key, planted))
    assert zoh.exponentials(matrix, folder=str(tmp_path)).tobytes() == planted.tobytes()
    tmp_path.chmod(0o777)
    try:
        assert zoh.exponentials(matrix, folder=str(tmp_path)).tobytes() != planted.tobytes()
        assert held.read_bytes() == zoh._sealed(key, planted)  # and not written either
    finally:
        tmp_path.chmod(0o755)


def test_the_hold_memos_key_holds_the_processor_and_the_blas_kernel(monkeypatch, tmp_path):
    """scipy's expm squares through numpy's BLAS, whose kernels depend on the processor (or
    OPENBLAS_CORETYPE): a memo written on another machine is another key."""
    from wmr_control.model import zoh

    matrix = np.full((1, 2, 2), 0.5)
    monkeypatch.setattr(zoh, "_stamp", None)
    zoh.exponentials(matrix, folder=str(tmp_path))
    monkeypatch.setattr(zoh, "_stamp", None)
    monkeypatch.setattr(zoh, "_processor", lambda: "another processor")
    zoh.exponentials(matrix, folder=str(tmp_path))
    monkeypatch.setattr(zoh, "_stamp", None)
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Nehalem")
    zoh.exponentials(matrix, folder=str(tmp_path))
    assert len(list(tmp_path.glob("*.bin"))) == 3
    monkeypatch.undo()
    assert "flags" in zoh._processor()  # this machine's own, read from /proc/cpuinfo


def test_blocks_pickle_by_name_as_numbas_dispatchers_do():
    code = ("import pickle, sys\n"
            "from wmr_control.base import jit\n"
            "from wmr_control.model import plant\n"
            "for block in (jit.hypot, plant.state_finite):\n"
            "    again = pickle.loads(pickle.dumps(block))\n"
            "    print(again is block, type(again).__name__)\n"
            "print(pickle.loads(pickle.dumps(jit.hypot))(3.0, 4.0), 'numba' in sys.modules)\n")
    assert run_python(code, aot=True).split() == ["True", "Block", "True", "Block", "5.0",
                                                  "False"]


def test_two_threads_first_calls_at_once_both_run_from_the_module():
    """The module is looked for once, under a lock: a thread that came second waited for it
    (it found none and loaded numba's JIT, once)."""
    code = ("import sys, threading\n"
            "from wmr_control.base import jit\n"
            "from wmr_control.model import plant\n"
            "start = threading.Barrier(2)\n"
            "def first(block, *args):\n"
            "    start.wait()\n"
            "    block(*args)\n"
            "ts = [threading.Thread(target=first, args=(jit.hypot, 3.0, 4.0)),\n"
            "      threading.Thread(target=first, args=(plant.wrap_angle, 4.0))]\n"
            "[t.start() for t in ts]\n"
            "[t.join() for t in ts]\n"
            "print('numba' in sys.modules, type(jit.hypot).__name__, "
            "type(plant.wrap_angle).__name__)\n")
    for _ in range(3):
        assert run_python(code, aot=True).split() == ["False", "Block", "Block"]


STALE_BUILD = """
import os, sys
from pathlib import Path
import numba.pycc
from wmr_control.base import ahead
from wmr_control.sim import warm
folder = Path(sys.argv[1])
class CC:  # numba's pycc, as far as the build uses it: an edit is saved while it compiles
    def __init__(self, name):
        self.name = name
    def export(self, name, signature):
        return lambda fn: fn
    def compile(self):
        (folder / "sim" / "law.py").write_text("X = 2\\n")
        (Path(self.output_dir) / (self.name + ".so")).write_bytes(b"machine code")
numba.pycc.CC = CC
(folder / "sim").mkdir()
(folder / "sim" / "law.py").write_text("X = 1\\n")
try:
    warm.build_ahead_of_time(str(folder))
except warm.StaleBuild:
    print("stale", sorted(p.name for p in folder.iterdir()))
"""


def test_a_build_raced_by_an_edit_keeps_nothing(tmp_path):
    """The module is named by the sources read before anything is imported; an edit saved
    before the compile ended would give a module named for the new sources holding the old
    code: nothing is kept, and the next set-up builds again."""
    out = subprocess.run([sys.executable, "-c", STALE_BUILD, str(tmp_path)],
                         capture_output=True, text=True, timeout=300,
                         env={**os.environ, ahead.AHEAD_ENV: "0"})
    assert out.stdout.split() == ["stale", "['sim']"], out.stderr


def test_a_damaged_hold_memo_is_computed_again_never_read(tmp_path):
    """The set is sealed by a sha256 of its key and values: zeroed values, a flipped byte, a
    numpy header, a cut or a longer file are computed again (they were read as physics)."""
    from scipy.linalg import expm

    from wmr_control.model import zoh

    matrix = np.full((2, 3, 3), 0.3)
    expected = np.stack([expm(m) for m in matrix]).tobytes()
    zoh.exponentials(matrix, folder=str(tmp_path))
    (held,) = tmp_path.glob("*.bin")
    whole = held.read_bytes()
    flipped = bytearray(whole)
    flipped[10] ^= 1
    for damaged in (bytes(len(whole)), bytes(flipped), b"\x93NUMPY" + whole, whole[:-1],
                    whole + b"\0", b""):
        held.write_bytes(damaged)
        assert zoh.exponentials(matrix, folder=str(tmp_path)).tobytes() == expected
        assert held.read_bytes() == whole  # written again, whole
