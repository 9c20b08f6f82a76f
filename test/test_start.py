"""The start (issue 12): the carrot starts ``lead`` ahead of a robot on the path's start, at rest,
and speeds up over ``ramp``: no reverse, no saturated voltage, no singular sample at t = 0."""

import math

import numpy as np
import pytest

from wmr_control.control.fbl import FblParams
from wmr_control.paths.clock import carrot_at, time_ahead, warp
from wmr_control.paths.reference import PATHS, make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop


@pytest.mark.parametrize("name", sorted(PATHS))
def test_no_reverse_and_no_saturation_in_the_first_second_with_defaults(name):
    path = make_path(name)
    config = loop_config({})
    s = run_closed_loop(path, config, 1.0).series
    assert s["e_l"][0] == pytest.approx(0.0, abs=1e-12)
    assert s["e_theta"][0] == pytest.approx(0.0, abs=1e-12)
    assert np.min([s["omega_r_ref"], s["omega_l_ref"]]) >= 0.0  # never backwards
    limit = config.pid.output_limit(config.robot.motor.supply_voltage)
    assert np.max(np.abs([s["u_r"], s["u_l"]])) < 0.9 * limit  # well clear of the clamp
    assert not np.any(s["singular"]) and not np.any(s["ref_limited"])


@pytest.mark.parametrize("share", [0.0, 0.5])
def test_the_papers_start_stays_available(share):
    """``initial.lead = 0`` and ``initial.ramp = 0``: robot on the carrot, e_l(0) = -rho, and the
    law slows it down, as the paper's runs start: backwards at the wheel-speed limit with the
    references scaled as one (share 0); with the catch-up bounded, by half of the 3 rad/s
    headroom the carrot's 5 rad/s leave (3.5 rad/s)."""
    path = make_path("line")
    config = loop_config({"initial.lead": 0.0, "initial.ramp": 0.0,
                          "fbl.catch_up_share": share})
    s = run_closed_loop(path, config, 1.0).series
    assert s["e_l"][0] == pytest.approx(-FblParams().rho)
    limit = config.fbl.wheel_speed_limit
    steer = path.sample(0.0).speed / config.robot.chassis.wheel_radius
    expected = -limit if share == 0.0 else steer - share * (limit - steer)
    assert np.min([s["omega_r_ref"], s["omega_l_ref"]]) == pytest.approx(expected)


def test_the_lead_is_the_distance_to_the_carrot():
    path = make_path("circle")
    t = time_ahead(path, 0.0, 0.05, path.duration)
    c = path.sample(t)
    assert math.hypot(c.x, c.y) == pytest.approx(0.05, abs=1e-12)
    # on a circle of radius R the chord 2 R sin(w t / 2) is the lead
    assert 2 * path.radius * math.sin(0.5 * path.speed / path.radius * t) == pytest.approx(0.05)
    assert time_ahead(path, 3.0, 0.0, path.duration) == 3.0


def test_the_ramp_accelerates_the_carrot_uniformly_from_rest():
    path = make_path("line")  # 0.5 m/s along x
    ramp = 1.0
    assert carrot_at(path, -0.2, 0.0, 0.1, ramp).speed == 0.0  # waiting: at rest, at the lead
    assert carrot_at(path, -0.2, 0.0, 0.1, ramp).x == pytest.approx(0.05)
    for tau in (0.0, 0.25, 0.5, 0.99):
        c = carrot_at(path, tau, tau, 0.1, ramp)
        assert c.speed == pytest.approx(0.5 * tau / ramp)
        assert c.x == pytest.approx(0.05 + 0.5 * 0.5 * tau * tau / ramp)
    c = carrot_at(path, 3.0, 3.0, 0.1, ramp)  # then the path's own timing, half a ramp late
    assert (c.x, c.speed) == pytest.approx((0.5 * (3.0 - 0.5 + 0.1), 0.5))
    assert warp(2.0, 0.0) == (2.0, 1.0)
