"""The public Python API (``wmr_control.__all__``) and the example in its docstring."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import wmr_control


def test_every_public_name_resolves_to_its_module():
    for name in wmr_control.__all__:
        value = getattr(wmr_control, name)
        module = importlib.import_module(wmr_control._EXPORTS[name])
        assert value is getattr(module, name), name


def test_an_unknown_name_is_an_attribute_error_and_submodules_still_import():
    try:
        wmr_control.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("no AttributeError")
    from wmr_control import sim  # a subpackage, not an exported name

    assert sim.__name__ == "wmr_control.sim"


def test_importing_the_package_loads_nothing_heavy():
    code = ("import sys, wmr_control\n"
            "print(sorted(m for m in ('numpy', 'numba', 'scipy', 'rclpy', 'matplotlib')\n"
            "             if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_the_docstring_example_runs_and_gives_wmr_simulates_figure():
    """The example a user copies (also in docs/api.md) runs as written and prints the settled
    cross-track RMS of the mixed path that the same run computed here gives."""
    example = re.search(r"::\n\n((?:    .*\n|\n)+)", wmr_control.__doc__).group(1)
    code = "\n".join(line[4:] for line in example.splitlines())
    assert len(code.strip().splitlines()) <= 10
    docs = (Path(__file__).resolve().parents[1] / "docs" / "api.md").read_text()
    assert code.strip() in docs  # the docs show the example that runs here
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300).stdout.strip()
    config = wmr_control.loop_config({"fbl.k_l": -40.0, "fbl.k_theta": -60.0})
    result = wmr_control.run_closed_loop(wmr_control.make_path("mixed"), config, 40.0)
    rms = wmr_control.run_metrics(result.series, config)["cross_track_rms_settled_m"]
    assert out == f"{rms * 1e3:.2f} mm"
    assert 0 < rms < 0.05  # the paper's gains track the mixed path within centimetres
