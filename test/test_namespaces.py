"""Two robots in one ROS domain, each in its own namespace, run as two graphs (two processes)
at the same time: neither sees the other (topics, and simulated time: /clock is global). And
the other isolation: each ROS test on a DDS domain of its own."""

import fcntl
import json
import os

import pytest
from conftest import DOMAIN_LOCKS

from wmr_control.paths.reference import make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop, run_metrics


def test_two_lockstep_graphs_in_two_namespaces_each_run_as_alone(tmp_path, processes):
    runs = {"robot1": "line", "robot2": "circle"}
    procs = {ns: processes.start("wmr", "bringup", "--lockstep", "--namespace", ns, "--trajectory",
                                 trajectory, "--duration", "4", "--quiet", "--json",
                                 str(tmp_path / f"{ns}.json"))
             for ns, trajectory in runs.items()}
    for ns, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, (ns, err)
    for ns, trajectory in runs.items():
        got = json.loads((tmp_path / f"{ns}.json").read_text())["metrics"]
        config = loop_config({})
        batch = run_metrics(run_closed_loop(make_path(trajectory), config, 4.0).series, config)
        for key in ("e_l_max_m", "e_theta_max_rad", "energy_j", "cross_track_max_m"):
            assert got[key] == pytest.approx(batch[key], rel=1e-6, abs=1e-9), (ns, key)


def test_each_ros_test_runs_on_a_domain_it_holds(context, ros_domain):
    """The test's context and what it starts (the environment) are on its domain, and the
    domain's lock is held: no concurrent test, of this suite or another, can take it."""
    assert context.get_domain_id() == ros_domain == int(os.environ["ROS_DOMAIN_ID"])
    fd = os.open(DOMAIN_LOCKS / f"{ros_domain}.lock", os.O_RDWR)
    try:
        with pytest.raises(BlockingIOError):
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        os.close(fd)
