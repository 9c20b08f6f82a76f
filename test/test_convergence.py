"""From any start the loop converges (issue 27): the start that locked the paper's law into a
limit cycle, a grid of starts on every path for every variant, starts users make, and
disturbances mid-run. Each run is the batch closed loop on the dynamic plant (motors, current
limit, stiction); a start converges when its last 10 s of 60 s have a median |e_l| within 2x
of the on-path start's and at most 1 % limited references (convergence.py)."""

import math

import numpy as np
import pytest
import yaml
from conftest import REPO

from wmr_control.paths.reference import PATHS, make_path, path_from_points
from wmr_control.sim.config import Faults, InitialPose, loop_config
from wmr_control.sim.convergence import MapSpec, run_map, window_figures
from wmr_control.sim.disturbances import HeldWheel, Push, Restart, Sag, recovery, run_disturbed
from wmr_control.sim.loop import run_closed_loop

DURATION, WINDOW = 60.0, 10.0


def last_window(trajectory: str, values: dict) -> tuple[float, float]:
    s = run_closed_loop(make_path(trajectory), loop_config(values), DURATION).series
    median, share, _ = window_figures(s, DURATION, WINDOW)
    return median, share


@pytest.mark.parametrize("share, cycles", [(0.5, False), (0.0, True)])
def test_the_issues_start_converges_and_the_old_limit_cycles(share, cycles):
    """wmr simulate --trajectory lemniscate --set initial.x=0 --set initial.y=0 --set
    initial.theta=0: heading 0 where the path starts at 45 deg. With the references scaled
    as one (share 0) the run locks into the cycle: 6.7 mm, 94 % limited, to the end."""
    on_path, _ = last_window("lemniscate", {"fbl.catch_up_share": share})
    median, limited = last_window("lemniscate", {"fbl.catch_up_share": share, "initial.x": 0.0,
                                                 "initial.y": 0.0, "initial.theta": 0.0})
    if cycles:
        assert median > 100 * on_path and limited > 0.9
    else:
        assert median <= 2 * on_path and limited <= 0.01


@pytest.mark.parametrize("variant", [{}, {"fbl.curvature_compensation": 1.0},
                                     {"fbl.chord_goal": 1.0}], ids=["paper", "curvature",
                                                                    "chord"])
@pytest.mark.parametrize("trajectory", sorted(PATHS))
def test_a_grid_of_starts_converges(trajectory, variant):
    """Every 45 deg of heading error at the path's start and 0.5 m either side of it, and
    0.5 m behind it: 24 starts per path and variant, each within 2x of the on-path median
    |e_l| and at most 1 % limited over its last 10 s, settled (|e_l| within 1 mm and no
    limit for good) well before that window begins."""
    spec = MapSpec(trajectory, variant, headings=tuple(np.linspace(-math.pi, math.pi, 9)[:-1]),
                   offsets=(-0.5, 0.0, 0.5), alongs=(0.0,), duration=DURATION, window=WINDOW)
    reference, starts = run_map(spec, workers=1)
    assert reference.status == "ok" and reference.limited_share == 0.0
    failed = [(round(s.heading, 2), s.offset, s.e_l_median, s.limited_share)
              for s in starts if not s.converged]
    assert not failed
    assert max(s.settled_at for s in starts) < DURATION - WINDOW - 10.0


def test_the_same_grid_locks_the_old_limit_into_cycles():
    """The test above can fail: with the references scaled as one, the lemniscate's starts at
    the path's start point with a heading error cycle (6 of the 8 headings)."""
    spec = MapSpec("lemniscate", {"fbl.catch_up_share": 0.0},
                   headings=tuple(np.linspace(-math.pi, math.pi, 9)[:-1]), offsets=(0.0,),
                   duration=DURATION, window=WINDOW)
    _, starts = run_map(spec, workers=1)
    assert sum(not s.converged for s in starts) >= 4


def test_a_plan_far_from_the_robot_converges():
    """A planner's path (waypoints, 52 s long) starting 3 m from the robot, which faces away
    from it (with the references scaled as one, the robot never catches the carrot: 9.8 m
    behind after 40 s, limited all along)."""
    path = path_from_points([(3.0, 0.0), (8.0, 0.0), (8.0, 4.0), (25.0, 4.0)], 0.5)
    on = loop_config({})
    far = loop_config({"initial.x": 0.0, "initial.y": -1.0, "initial.theta": math.pi})
    s_on = run_closed_loop(path, on, 40.0).series
    s_far = run_closed_loop(path, far, 40.0).series
    ref, _, _ = window_figures(s_on, 40.0, WINDOW)
    median, limited, settled = window_figures(s_far, 40.0, WINDOW)
    assert median <= 2 * ref and limited <= 0.01 and settled < 30.0


EVENTS = {  # event, the recovery time claimed for it (docs/convergence.md)
    "push 0.3 m aside": (Push(20.0, 0.3), 5.0),
    "restart mid-path": (Restart(20.0), 15.0),
    "a wheel held 0.5 s": (HeldWheel(20.0, 0.5), 3.0),
    "supply at half for 1 s": (Sag(20.0, 1.0, 0.5), 1.5),
}


HALF_GAINS = {"fbl.k_l": -20.0, "fbl.k_theta": -30.0}


@pytest.mark.parametrize("latency, gains, converges", [
    (1, {}, True), (2, {}, False), (2, HALF_GAINS, True)])
def test_the_delay_margin_of_the_papers_gains_is_one_period(latency, gains, converges):
    """Feedback one inner period (5 ms) late: the mixed path is tracked as without latency;
    two periods late lock the paper's gains (K_l = -40, K_theta = -60) into a limit cycle at
    the wheel-speed and voltage limits, which half the gains still converge from. The margin
    is what a wall-clock graph must keep (docs/tests.md: real-time claims)."""
    config = loop_config(gains)
    s = run_closed_loop(make_path("mixed"), config, 8.0, faults=Faults(latency=latency)).series
    last = s["t"] > 7.0
    limited, error = s["ref_limited"][last].mean(), np.abs(s["e_l"][last]).max()
    if converges:  # no reference limited in the last second, e_l within 1 mm
        assert limited == 0.0 and error < 1e-3, (limited, error)
    else:  # limited throughout, 0.1 m off and more, the voltage at the supply
        assert limited == 1.0 and error > 0.1, (limited, error)
        assert np.abs(s["u_r"][last]).max() == config.robot.motor.supply_voltage


@pytest.mark.parametrize("trajectory", ["lemniscate", "circle"])
@pytest.mark.parametrize("name", list(EVENTS))
def test_disturbances_recover_to_the_undisturbed_figures(trajectory, name):
    """After the event: |e_l| within 1 mm and the references unlimited for good within the
    stated time, then 10 s whose median |e_l| is within 2x of the undisturbed run's over the
    same 10 s, with no limited reference."""
    event, claimed = EVENTS[name]
    path, config = make_path(trajectory), loop_config({})
    undisturbed = run_disturbed(path, config, 45.0, None)
    disturbed = run_disturbed(path, config, 45.0, event)
    assert np.max(np.abs(disturbed["e_l"][disturbed["t"] > event.t])) > 1e-3  # it did act
    r = recovery(disturbed, undisturbed, event)
    assert r.recovered_after <= claimed
    assert r.e_l_median <= 2 * r.undisturbed_e_l_median + 1e-12
    assert r.limited_share == 0.0


def test_the_documented_params_files_put_the_robot_on_the_default_paths_start():
    """`ros2 run wmr_control sim_plant --ros-args --params-file config/robot.yaml
    --params-file config/wmr_control.yaml` starts where bringup and the launch file put the
    robot: the carrot's default path's start, heading at the carrot."""
    doc = yaml.safe_load((REPO / "config" / "wmr_control.yaml").read_text())
    plant = doc["sim_plant"]["ros__parameters"]
    carrot = doc["carrot"]["ros__parameters"]
    start = InitialPose().resolve(make_path(carrot["trajectory"]))
    assert (plant["initial.x"], plant["initial.y"], plant["initial.theta"]) == (
        start.x, start.y, start.theta)


def test_a_restart_far_behind_closes_the_gap_at_the_catch_up_rate():
    """The line's carrot is 10 m ahead 20 s after the start: a restarted robot closes the gap
    at half the headroom the carrot's 0.5 m/s leave, (0.8 - 0.5) / 2 = 0.15 m/s, so it is
    back after about 10 / 0.15 = 67 s, and tracks as if undisturbed."""
    path, config = make_path("line", {"line.speed": 0.5}), loop_config({})
    event = Restart(20.0)
    undisturbed = run_disturbed(path, config, 110.0, None)
    disturbed = run_disturbed(path, config, 110.0, event)
    r = recovery(disturbed, undisturbed, event)
    assert 10.0 / 0.15 - 5.0 <= r.recovered_after <= 10.0 / 0.15 + 10.0
    assert r.e_l_median <= 2 * r.undisturbed_e_l_median + 1e-12 and r.limited_share == 0.0


def test_wmr_convergence_passes_fails_and_refuses_in_one_line(tmp_path, capsys):
    """The command: exit 0 when every start converges, 1 with the old limit on the issue's
    start, 2 and one line for a key the grid owns, an unaffordable run or a bad value."""
    import json

    from wmr_control.cli.main import main

    doc = tmp_path / "map.json"
    small = ["--variant", "paper", "--headings", "4", "--duration", "30", "--workers", "1"]
    assert main(["convergence", "--trajectory", "lemniscate", *small, "--offsets", "0",
                 "--json", str(doc)]) == 0
    (only,) = json.loads(doc.read_text())["maps"]
    assert only["starts"] == only["converged"] == 4 and not only["failed"]
    assert main(["convergence", "--trajectory", "lemniscate", *small, "--offsets", "0",
                 "--set", "fbl.catch_up_share=0"]) == 1
    assert "FAIL:" in capsys.readouterr().out
    for bad, words in ((["--set", "initial.x=0"], "set by the map's grid"),
                       (["--duration", "1e12"], "control steps"),
                       (["--set", "fbl.k_l=5"], "fbl.k_l"),
                       (["--offsets", "1:0:3"], "--offsets")):
        assert main(["convergence", "--trajectory", "line", *small, *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err


@pytest.mark.parametrize("share, accepted", [(0.0, True), (0.25, True), (0.6, True),
                                             (0.75, False), (1.0, False), (1e-300, False)])
def test_only_shares_that_converge_are_accepted(share, accepted):
    """Above 0.6 the limit cycle returns (0.75: 6 of 195 grid starts, 1: 14); below 0.25 the
    catch-up cannot close a gap (1e-300: the on-path start itself 3.3 mm behind)."""
    from wmr_control.base.spec import ParameterError

    if accepted:
        assert loop_config({"fbl.catch_up_share": share}).fbl.catch_up_share == share
    else:
        with pytest.raises(ParameterError, match="catch_up_share"):
            loop_config({"fbl.catch_up_share": share})


def test_a_maps_outputs_are_plain_numbers_and_its_worst_ignores_a_diverged_start(tmp_path):
    from wmr_control.cli.main import main
    from wmr_control.sim.convergence import StartResult, summarise

    csv = tmp_path / "map.csv"
    assert main(["convergence", "--trajectory", "line", "--variant", "paper", "--headings", "2",
                 "--offsets", "0", "--duration", "40", "--workers", "1",
                 "--csv", str(csv), "--plot", str(tmp_path / "map.svg")]) == 0
    rows = [line.split(",") for line in csv.read_text().splitlines()[1:]]
    assert all(math.isfinite(float(r[3])) for r in rows)  # headings: no np.float64(...)
    assert (tmp_path / "map.svg").read_text().lstrip().startswith("<?xml")
    ok = StartResult(0, 0, 0, 0, 0, 0, "ok", 1e-3, 0.0, 1.0, True)
    bad = StartResult(0, 0, 0, 0, 0, 0, "diverged: at t = 1 s", math.nan, math.nan, math.nan)
    for order in ([ok, bad], [bad, ok]):
        s = summarise(ok, order)
        assert (s["worst_e_l_median_m"], s["diverged"], s["converged"]) == (1e-3, 1, 1)
    with pytest.raises(ValueError, match="more than 100000"):
        MapSpec("line", headings=tuple(range(720)), offsets=tuple(range(200)))
