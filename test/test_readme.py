"""The README and docs/ stay true: the set-up commands, CI's command and the parameter tables."""

import re
from pathlib import Path

from wmr_control.paths.reference import PATHS, path_fields
from wmr_control.sim.config import all_specs

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
PARAMETERS = (REPO / "docs" / "parameters.md").read_text()  # the tables of the keys


def load_tables():
    import importlib.util

    script = REPO / "tools" / "param_tables.py"
    spec = importlib.util.spec_from_file_location("param_tables", script)
    tables = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tables)
    return tables


def first_commands():
    block = re.search(r"```bash\n(.*?)```", README, re.S).group(1)
    return [line.split("#")[0].strip() for line in block.splitlines() if line.strip()]


def test_first_two_commands_are_the_main_job_and_the_tests():
    main_job, tests = first_commands()[:2]
    assert main_job.startswith("./wmr bringup --trajectory lemniscate --lockstep")
    assert tests == "./run-tests"
    assert "./run-tests" in (REPO / ".ci" / "run").read_text()


def test_parameter_tables_are_current():
    """Regenerate with: .venv/bin/python tools/param_tables.py --update"""
    tables = load_tables()
    assert set(tables.PAGES) == set(tables.BLOCKS)
    for name, render in tables.BLOCKS.items():
        page = (REPO / tables.PAGES[name]).read_text()
        begin, end = tables.markers(name)
        assert page.split(begin, 1)[1].split(end, 1)[0] == render(), name


def test_every_parameter_is_documented():
    for key in all_specs():
        assert f"`{key}`" in PARAMETERS, key
    for name in PATHS:
        for key in path_fields(name):
            assert f"`{key}`" in PARAMETERS, key
