"""./run-tests' two passes (tools/run_suite.py): the arguments each pass gets, its exit status."""

import importlib.util
from pathlib import Path

import pytest

SPEC = importlib.util.spec_from_file_location(
    "run_suite", Path(__file__).resolve().parents[1] / "tools" / "run_suite.py")
run_suite = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(run_suite)


@pytest.fixture
def passes(monkeypatch):
    calls, statuses = [], []
    monkeypatch.delenv("WMR_TEST_WORKERS", raising=False)
    monkeypatch.setattr(run_suite, "run", lambda args: calls.append(args) or statuses.pop(0))
    return calls, statuses


def test_the_real_time_tests_run_alone_after_the_others(passes):
    calls, statuses = passes
    statuses += [0, 0]
    assert run_suite.main(["-q", "-m", "core or ros", "--junitxml=/r/run1.xml", "test/x.py"]) == 0
    first, second = calls
    assert first[:5] == ["-n", "auto", "--dist", "loadfile", "-m"]
    assert first[5] == "(core or ros) and not realtime" and "--junitxml=/r/run1.xml" in first
    assert second[:4] == ["-p", "no:xdist", "-m", "(core or ros) and realtime"]
    assert "--junitxml=/r/run1.realtime.xml" in second
    assert all(a in c for c in calls for a in ("-q", "test/x.py"))


@pytest.mark.parametrize("statuses, expected", [([0, 5], 0), ([5, 0], 0), ([5, 5], 5),
                                                ([1, 0], 1), ([0, 1], 1), ([2, 1], 2)])
def test_a_pass_without_tests_is_no_failure(passes, statuses, expected):
    passes[1].extend(statuses)
    assert run_suite.main([]) == expected


def test_zero_workers_is_one_plain_run(passes, monkeypatch):
    calls, statuses = passes
    statuses.append(3)
    monkeypatch.setenv("WMR_TEST_WORKERS", "0")
    assert run_suite.main(["-m", "core"]) == 3 and calls == [["-m", "core"]]


@pytest.mark.parametrize("given", [["-mcore"], ["-m", "core"]])
def test_every_form_of_the_marks_reaches_both_passes(passes, given):
    calls, statuses = passes
    statuses += [0, 0]
    run_suite.main(given)
    assert "(core) and not realtime" in calls[0] and "(core) and realtime" in calls[1]
    assert all(a not in c for c in calls for a in given if a != "-m")


def test_workers_and_reports_given_go_where_they_belong(passes):
    calls, statuses = passes
    statuses += [0, 0]
    run_suite.main(["-n", "3", "--dist=load", "--junit-xml", "out.v2/run.xml", "-x"])
    first, second = calls
    assert first[:4] == ["-n", "3", "--dist", "load"] and "--junitxml=out.v2/run.xml" in first
    assert "-n" not in second and "--dist" not in second and "-x" in second
    assert "--junitxml=out.v2/run.realtime.xml" in second


def test_an_interrupted_first_pass_ends_the_run(passes):
    calls, statuses = passes
    statuses += [2, 0]
    assert run_suite.main([]) == 2 and len(calls) == 1
