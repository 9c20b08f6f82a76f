"""The package's layers, read from its source: imports point down only, no cycles, rclpy only
under ``nodes/``, argv and printing only under ``cli/``; and its dependencies are declared."""

from __future__ import annotations

import ast
import functools
import re
import shutil
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "wmr_control"
#: Bottom to top: a module imports from its own layer or below.
LAYERS = ("base", "model", "paths", "control", "storage", "analysis", "sim", "paper", "graph",
          "nodes", "cli")
ROS_ONLY_UNDER = "nodes"
ROS_MODULES = ("rclpy", "builtin_interfaces", "rcl_interfaces", "rosgraph_msgs", "std_msgs",
               "std_srvs", "geometry_msgs", "nav_msgs", "sensor_msgs", "tf2_msgs",
               "visualization_msgs", "diagnostic_msgs", "nav2_msgs")


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.lru_cache(maxsize=8)
def imports(root: Path) -> dict[str, dict[str, int]]:
    """Every module of the package -> the modules it imports (anywhere in it: a lazy import
    inside a function counts) -> the line of the first such import."""
    out: dict[str, dict[str, int]] = {}
    for path in sorted(root.rglob("*.py")):
        name = module_name(path, root)
        found: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level:
                raise AssertionError(f"{path}:{node.lineno}: a relative import")
            if isinstance(node, ast.ImportFrom):
                targets = [f"{node.module}.{a.name}" for a in node.names]
                targets = [t if _is_module(t, root) else node.module for t in targets]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for t in targets:
                found.setdefault(t, node.lineno)
        out[name] = found
    return out


def _is_module(dotted: str, root: Path) -> bool:
    rel = Path(*dotted.split(".")[1:])
    return (root / rel).with_suffix(".py").exists() or (root / rel).is_dir()


def layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else len(LAYERS)


def problems(root: Path) -> list[str]:
    """Upward imports, cycles, rclpy outside nodes/, argv or printing outside cli/."""
    graph = imports(root)  # read once per folder (the planted copies are folders of their own)
    package = root.name
    found = []
    for module, targets in graph.items():
        for target, line in targets.items():
            if target.startswith(package + ".") and layer(target) > layer(module):
                found.append(f"upward: {module}:{line} imports {target}")
            if (target.split(".")[0] in ROS_MODULES
                    and not module.startswith(f"{package}.{ROS_ONLY_UNDER}")):
                found.append(f"ROS outside nodes/: {module}:{line} imports {target}")
    state: dict[str, int] = {}

    def visit(module: str, stack: list[str]) -> None:
        state[module] = 1
        stack.append(module)
        for target in graph[module]:
            if target not in graph:
                continue
            if state.get(target) == 1:
                found.append("cycle: " + " -> ".join(stack[stack.index(target):] + [target]))
            elif not state.get(target):
                visit(target, stack)
        stack.pop()
        state[module] = 2

    for module in graph:
        if not state.get(module):
            visit(module, [])
    for path in sorted(root.rglob("*.py")):
        module = module_name(path, root)
        if module.startswith(f"{package}.cli"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "print":
                found.append(f"printing outside cli/: {module}:{node.lineno}")
            if (isinstance(node, ast.Attribute) and node.attr in ("argv", "stdout", "stderr")
                    and getattr(node.value, "id", None) == "sys"):
                found.append(f"sys.{node.attr} outside cli/: {module}:{node.lineno}")
            if isinstance(node, (ast.Import, ast.ImportFrom)) and "argparse" in [
                    a.name for a in node.names] + [getattr(node, "module", None)]:
                found.append(f"argparse outside cli/: {module}:{node.lineno}")
    return found


def test_imports_point_down_only_with_no_cycle():
    assert problems(PACKAGE) == []


def test_one_module_owns_the_stop_signals():
    """Handlers, held stops, early stops and self-stops live in base/stop.py alone."""
    owners = set()
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and getattr(node.value, "id", None) in
                    ("signal", "_signal") and node.attr in ("signal", "raise_signal",
                                                            "getsignal", "SIG_IGN")):
                owners.add(module_name(path, PACKAGE))
    assert owners == {"wmr_control.base.stop"}


def test_every_module_sits_in_a_layer():
    loose = [m for m in imports(PACKAGE) if layer(m) == len(LAYERS) and m != "wmr_control"]
    assert loose == []


@pytest.mark.parametrize("planted, expected", [
    ("wmr_control/base/spec.py", "upward: wmr_control.base.spec:"),
    ("wmr_control/cli/args.py", "cycle: "),
    ("wmr_control/model/plant.py", "ROS outside nodes/"),
])
def test_a_planted_back_import_is_caught(tmp_path, planted, expected):
    """The check fails on a new back arrow, a cycle or rclpy below nodes/ (planted into a
    copy of the package)."""
    copy = tmp_path / "wmr_control"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    line = {"wmr_control/base/spec.py": "from wmr_control.cli.main import main\n",
            "wmr_control/cli/args.py": "from wmr_control.cli.outputs import write_output\n",
            "wmr_control/model/plant.py": "import rclpy\n"}[planted]
    target = tmp_path / planted
    target.write_text(target.read_text() + "\n\ndef _planted():\n    " + line)
    if planted == "wmr_control/cli/args.py":  # outputs imports args: now a loop
        assert "wmr_control.cli.args" in (copy / "cli" / "outputs.py").read_text()
    assert any(p.startswith(expected) for p in problems(copy)), problems(copy)


# Dependencies --------------------------------------------------------------------------------

#: import name -> distribution name, where they differ
DISTRIBUTIONS = {"yaml": "PyYAML", "distributed": "distributed", "foxglove": "foxglove-sdk"}
NO_ROSDEP_KEY = ("rosbags", "foxglove")  # pip only (package.xml says so in a comment)
OPTIONAL = {"distributed": "dask"}  # import -> the extra that brings it


def third_party_imports() -> set[str]:
    stdlib = set(sys.stdlib_module_names) | {"_signal"}
    names = set()
    for targets in imports(PACKAGE).values():
        names |= {t.split(".")[0] for t in targets}
    return {n for n in names if n not in stdlib and n != "wmr_control"}


def declared() -> tuple[set[str], dict[str, set[str]], set[str]]:
    """setup.py's install_requires and extras (names), package.xml's exec_depend keys."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("ament_register",
                                                  REPO / "tools" / "ament_register.py")
    reader = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(reader)  # reads setup()'s arguments with a stand-in setuptools
    kwargs = reader.setup_kwargs(REPO)
    name = re.compile(r"[A-Za-z0-9_.-]+")
    requires = {name.match(r).group(0) for r in kwargs["install_requires"]}
    extras = {k: {name.match(r).group(0) for r in v} for k, v in kwargs["extras_require"].items()}
    xml = (REPO / "package.xml").read_text()
    keys = set(re.findall(r"<exec_depend[^>]*>([^<]+)</exec_depend>", xml))
    return requires, extras, keys


def test_every_runtime_import_is_declared():
    requires, extras, keys = declared()
    missing = []
    for module in sorted(third_party_imports()):
        dist = DISTRIBUTIONS.get(module, module)
        if module in ROS_MODULES:
            if module not in keys:
                missing.append(f"{module}: no <exec_depend> in package.xml")
        elif module in OPTIONAL:
            if dist not in extras.get(OPTIONAL[module], set()):
                missing.append(f"{module}: not in the [{OPTIONAL[module]}] extra")
        elif dist not in requires:
            missing.append(f"{module}: not in setup.py's install_requires")
        elif module not in NO_ROSDEP_KEY and f"python3-{module}" not in keys and not (
                module == "yaml" and "python3-yaml" in keys):
            missing.append(f"{module}: no python3-{module} <exec_depend> in package.xml")
    assert missing == []


def test_nothing_declared_is_unused():
    requires, extras, keys = declared()
    used = {DISTRIBUTIONS.get(m, m) for m in third_party_imports()}
    assert requires - used == set()
    assert {k for k in keys if k in ROS_MODULES} <= third_party_imports()


def test_the_wmr_command_loads_no_ros_until_a_ros_command_runs():
    """``wmr simulate`` and ``--help`` need no rclpy: the ROS subcommands import it when they
    run (their modules are under nodes/)."""
    import subprocess

    code = ("import sys, wmr_control.cli.main\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_the_command_line_is_built_without_numpy():
    """``wmr --help`` and a usage error answer before numpy, the simulator or a bag reader
    load: the parser is built from names (``cli.parser``), a subcommand imports what it runs."""
    import subprocess

    code = ("import sys\n"
            "from wmr_control.cli.main import main\n"
            "from wmr_control.cli.parser import build_parser\n"
            "build_parser().format_help()\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'numpy', 'yaml', 'numba', "
            "'scipy', 'rosbags', 'matplotlib', 'rclpy'}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_the_names_the_command_line_offers_are_the_registries():
    from wmr_control.control import CONTROLLER_NAMES
    from wmr_control.control.outer_laws import CONTROLLERS
    from wmr_control.paths import PATH_NAMES
    from wmr_control.paths.reference import PATHS
    from wmr_control.sim import FBL_VARIANTS
    from wmr_control.sim.convergence import VARIANTS

    assert PATH_NAMES == tuple(sorted(PATHS))
    assert CONTROLLER_NAMES == tuple(sorted(CONTROLLERS))
    assert FBL_VARIANTS == tuple(VARIANTS)


def test_the_launch_files_imports_are_declared():
    """The installed launch file imports launch and launch_ros: package.xml names them."""
    _, _, keys = declared()
    used = set()
    for path in (REPO / "launch").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                used.add(node.module.split(".")[0])
            elif isinstance(node, ast.Import):
                used |= {a.name.split(".")[0] for a in node.names}
    used -= set(sys.stdlib_module_names) | {"wmr_control"}
    assert used == {"launch", "launch_ros"} and used <= keys
