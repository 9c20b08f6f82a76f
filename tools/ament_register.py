"""Register the editable install of this package in the ament index of a venv (run by
tools/venv_setup.sh; usage: ament_register.py REPOSITORY_ROOT VENV).

An editable pip install puts the console scripts in VENV/bin and nothing in the ament index, so
``ros2 pkg``, ``ros2 run``, ``ros2 launch`` and ``get_package_share_directory`` do not find the
package. This lays out under VENV what ``colcon build --symlink-install`` lays out under
``install/<pkg>``, from the same source of truth (setup.py's ``data_files`` and
``console_scripts``):

- each ``data_files`` entry (the index marker, package.xml, config/*.yaml, launch/*.py) as a
  symlink to the repository's file, so an edit shows at once, as the code does (a copy would go
  stale silently until the next set-up);
- ``lib/<pkg>/<executable>`` for each console script, a symlink to VENV/bin/<executable>
  (where ``ros2 run`` and launch_ros look).

Each link is replaced atomically (never missing for a process reading it); links and files in
``share/<pkg>`` and ``lib/<pkg>`` that setup.py no longer names are removed. Exit 1 with one
line if a console script is missing from VENV/bin.
"""

from __future__ import annotations

import os
import sys
import types
from pathlib import Path
from typing import Any


def setup_kwargs(root: Path) -> dict[str, Any]:
    """The keyword arguments setup.py passes to ``setup()`` (run with a stand-in setuptools)."""
    captured: dict[str, Any] = {}
    fake = types.ModuleType("setuptools")
    fake.setup = lambda **kwargs: captured.update(kwargs)  # type: ignore[attr-defined]
    fake.find_packages = lambda *args, **kwargs: []  # type: ignore[attr-defined]
    saved, cwd = sys.modules.get("setuptools"), os.getcwd()
    sys.modules["setuptools"] = fake
    try:
        os.chdir(root)  # setup.py globs relative to its folder
        code = compile((root / "setup.py").read_text(), str(root / "setup.py"), "exec")
        exec(code, {"__name__": "__main__", "__file__": str(root / "setup.py")})
    finally:
        os.chdir(cwd)
        if saved is None:
            del sys.modules["setuptools"]
        else:
            sys.modules["setuptools"] = saved
    return captured


def wanted_links(root: Path, venv: Path, kwargs: dict[str, Any]) -> dict[Path, Path]:
    """Link path under the venv -> the file it points at."""
    links: dict[Path, Path] = {}
    for dest, files in kwargs.get("data_files", []):
        for name in files:
            links[venv / dest / Path(name).name] = root / name
    package = kwargs["name"]
    for spec in kwargs.get("entry_points", {}).get("console_scripts", []):
        exe = spec.split("=", 1)[0].strip()
        links[venv / "lib" / package / exe] = venv / "bin" / exe
    return links


def link(path: Path, target: Path) -> None:
    """Make ``path`` a relative symlink to ``target``, atomically; no-op when it already is."""
    rel = os.path.relpath(target, path.parent)
    if path.is_symlink() and os.readlink(path) == rel:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(rel)
    os.replace(tmp, path)


def prune(folder: Path, keep: set[Path]) -> None:
    """Remove files and links under ``folder`` that are not in ``keep``, then empty folders."""
    if not folder.is_dir():
        return
    for dirpath, dirnames, filenames in os.walk(folder, topdown=False):
        for name in filenames + [d for d in dirnames if Path(dirpath, d).is_symlink()]:
            path = Path(dirpath, name)
            if path not in keep:
                path.unlink()
        if Path(dirpath) != folder and not os.listdir(dirpath):
            os.rmdir(dirpath)


def register(root: Path, venv: Path) -> dict[Path, Path]:
    """Lay out the package under ``venv`` (see the module docstring); the links made."""
    kwargs = setup_kwargs(root)
    links = wanted_links(root, venv, kwargs)
    missing = [str(t) for t in links.values() if not os.access(t, os.R_OK)]
    missing += [str(t) for p, t in links.items()
                if p.parent.parent == venv / "lib" and not os.access(t, os.X_OK)]
    if missing:
        raise SystemExit(f"wmr: error: cannot register {kwargs['name']} in the ament index of "
                         f"{venv}: missing or not executable: {', '.join(sorted(set(missing)))}")
    for path, target in links.items():
        link(path, target)
    package = kwargs["name"]
    for folder in (venv / "share" / package, venv / "lib" / package):
        prune(folder, set(links))
    return links


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit("usage: ament_register.py REPOSITORY_ROOT VENV")
    register(Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve())
