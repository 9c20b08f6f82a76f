"""Outer loop: eq. 8 errors, the corrected Jacobian (eq. 9-12), eq. 13-14, singularities."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from wmr_control.base.spec import ParameterError
from wmr_control.control.fbl import (
    FblParams,
    fbl_law,
    jacobians,
    limit_wheel_speeds,
    tracking_errors,
)
from wmr_control.model.plant import KinematicPlant, Pose, arc_step, body_velocity
from wmr_control.paths.reference import CarrotPoint, make_path

R, B = 0.1, 0.5  # default wheel radius and track width


def test_errors_use_atan2_and_wrap():
    # Carrot behind and to the left: tan^-1(e_y/e_x) would give -pi/4, atan2 gives 3pi/4.
    err = tracking_errors(Pose(0, 0, 0), CarrotPoint(0, -1, 1, 0, 0), rho=0.0)
    assert err.e_theta == pytest.approx(3 * math.pi / 4)
    # Wrapped into (-pi, pi]: bearing 170 deg seen from heading -170 deg is -20 deg.
    err = tracking_errors(Pose(0, 0, math.radians(-170)),
                          CarrotPoint(0, math.cos(math.radians(170)), math.sin(math.radians(170)),
                                      0, 0), rho=0.0)
    assert err.e_theta == pytest.approx(math.radians(-20))
    err = tracking_errors(Pose(0, 0, 0), CarrotPoint(0, -2, 0, 0, 0), rho=0.5)
    assert err.e_theta == pytest.approx(math.pi) and err.e_l == pytest.approx(1.5)


def test_jacobian_gives_the_error_derivative():
    """ERRATA eq. 9-12: d/dt (e_l, e_theta) = f_1R v_ref + f_2 omega, with d (not e_l) below."""
    rng = np.random.default_rng(7)
    rho, h = 0.3, 1e-6
    for _ in range(30):
        pose = Pose(*rng.uniform(-1, 1, 2), rng.uniform(-math.pi, math.pi))
        carrot = CarrotPoint(0, *rng.uniform(-2, 2, 2), *rng.uniform(-0.5, 0.5, 2))
        w = rng.uniform(-5, 5, 2)
        if math.hypot(carrot.x - pose.x, carrot.y - pose.y) < 0.3:
            continue
        f_1r, f_2 = jacobians(pose, carrot, R, B)
        predicted = np.array(f_1r) @ (carrot.vx, carrot.vy) + np.array(f_2) @ w
        v, th_d = body_velocity_default(*w)
        e0 = tracking_errors(pose, carrot, rho)
        moved = tracking_errors(arc_step(pose, v, th_d, h),
                                CarrotPoint(h, carrot.x + h * carrot.vx, carrot.y + h * carrot.vy,
                                            carrot.vx, carrot.vy), rho)
        numeric = ((moved.e_l - e0.e_l) / h, math.remainder(moved.e_theta - e0.e_theta,
                                                            math.tau) / h)
        assert predicted == pytest.approx(numeric, rel=1e-4, abs=1e-5)


def body_velocity_default(w_r, w_l):
    from wmr_control.model.robot import RobotParams

    return body_velocity(RobotParams(), w_r, w_l)


def test_eq13_makes_the_errors_decay_exponentially():
    """ERRATA: on the ideal kinematic plant, e(t) = e(0) exp(K t) for any rho."""
    from wmr_control.model.robot import RobotParams

    params = FblParams(k_l=-4.0, k_theta=-6.0, rho=0.2, wheel_speed_limit=1e3)
    path = make_path("circle")
    robot = RobotParams()
    dt = 2e-4
    plant = KinematicPlant(robot, dt, Pose(-0.6, -0.4, 0.5))
    first = fbl_law(params, R, B, plant.state.pose, path.sample(0.0))
    assert not first.singular and not first.limited
    for k in range(1, int(1.0 / dt) + 1):
        t = (k - 1) * dt
        out = fbl_law(params, R, B, plant.state.pose, path.sample(t))
        plant.advance(out.omega_r_ref, out.omega_l_ref, dt)
        if k % 1000 == 0:
            now = tracking_errors(plant.state.pose, path.sample(k * dt), params.rho)
            # integration error: O(dt) of the carrot's motion within a step
            assert now.e_l == pytest.approx(first.e_l * math.exp(params.k_l * k * dt),
                                            rel=5e-3, abs=2e-5)
            assert now.e_theta == pytest.approx(first.e_theta * math.exp(params.k_theta * k * dt),
                                                rel=5e-3, abs=2e-5)


def test_abeam_singularity_is_bounded_and_turns_in_place():
    params = FblParams()
    out = fbl_law(params, R, B, Pose(0, 0, 0), CarrotPoint(0, 0.0, 1.0, 0.3, 0.0))
    assert out.singular
    assert all(math.isfinite(w) and abs(w) <= params.wheel_speed_limit
               for w in (out.omega_r_ref, out.omega_l_ref))
    assert out.omega_r_ref == pytest.approx(-out.omega_l_ref)  # no translation abeam
    assert out.omega_r_ref > 0  # turning left, toward the carrot


def test_abeam_band_is_continuous():
    """Through e_theta = pi/2 the translation command ramps: halving the sampling step halves the
    largest change (a jump, as with a clamped 1/cos of fixed sign, would not shrink)."""
    params = FblParams(wheel_speed_limit=1e6)

    def largest_change(samples):
        outs = [fbl_law(params, R, B, Pose(0, 0, 0),
                        CarrotPoint(0, math.cos(a), math.sin(a), 0.2, 0.1))
                for a in np.linspace(math.pi / 2 - 0.2, math.pi / 2 + 0.2, samples)]
        return np.max(np.abs(np.diff([o.omega_r_ref + o.omega_l_ref for o in outs])))

    coarse, fine = largest_change(401), largest_change(801)
    assert fine == pytest.approx(coarse / 2, rel=0.05)


def test_carrot_on_the_robot_is_bounded():
    params = FblParams()
    for carrot in (CarrotPoint(0, 0, 0, 0, 0), CarrotPoint(0, 1e-9, 0, 0.4, 0.1)):
        out = fbl_law(params, R, B, Pose(0, 0, 0.3), carrot)
        assert out.singular
        assert all(math.isfinite(v) for v in (out.omega_r_ref, out.omega_l_ref, out.e_l,
                                              out.e_theta))
        assert max(abs(out.omega_r_ref), abs(out.omega_l_ref)) <= params.wheel_speed_limit


@pytest.mark.parametrize("share, seconds", [(0.0, 4.0), (0.5, 8.0)])
def test_recovers_from_the_singular_set(share, seconds):
    """Starting abeam of a moving carrot, the law leaves the singular band and converges. The
    catch-up may use half the headroom (fbl.catch_up_share): a 0.5 m/s carrot is caught at
    (0.8 - 0.5) / 2 m/s instead of 0.3 m/s, so the 1 m gap takes about twice as long."""
    from wmr_control.model.robot import RobotParams

    params = FblParams(catch_up_share=share)
    path = make_path("line")
    plant = KinematicPlant(RobotParams(), 0.005, Pose(0.0, -1.0, 0.0))
    singular = []
    for k in range(round(seconds / 0.005)):
        out = fbl_law(params, R, B, plant.state.pose, path.sample(k * 0.005))
        singular.append(out.singular)
        plant.advance(out.omega_r_ref, out.omega_l_ref, 0.005)
    final = tracking_errors(plant.state.pose, path.sample(seconds), params.rho)
    assert singular[0] and not any(singular[-100:])
    assert abs(final.e_l) < 1e-3 and abs(final.e_theta) < 1e-3


@pytest.mark.parametrize("share", [0.0, 0.5])
def test_carrot_behind_reverses(share):
    """The paper's law reverses toward a carrot behind, scaled onto the limit (its heading
    feedback alone is beyond it at e_theta = pi)."""
    params = FblParams(catch_up_share=share)
    out = fbl_law(params, R, B, Pose(0, 0, 0), CarrotPoint(0, -1.0, 0.0, 0.0, 0.0))
    assert out.limited and out.omega_r_ref + out.omega_l_ref < 0
    assert max(abs(out.omega_r_ref), abs(out.omega_l_ref)) == params.wheel_speed_limit


def test_limit_keeps_the_turn_radius():
    w_r, w_l, limited = limit_wheel_speeds(20.0, 10.0, 8.0)
    assert limited and (w_r, w_l) == (8.0, 4.0)
    assert limit_wheel_speeds(2.0, -3.0, 8.0) == (2.0, -3.0, False)


def test_gains_must_be_negative():
    with pytest.raises(ParameterError, match="fbl.k_l"):
        FblParams(k_l=40.0)
    with pytest.raises(ParameterError, match="fbl.k_theta"):
        FblParams(k_theta=0.0)
    with pytest.raises(ParameterError, match="fbl.rate"):
        FblParams(rate=20.0)  # Euler-discrete loop unstable above 2/60 s
    with pytest.raises(ParameterError, match="fbl.rate"):
        FblParams(rate=40.0, k_theta=-100.0)


def test_fbl_law_solves_eq_13_with_the_tested_jacobians(monkeypatch):
    """eq. 13 is f_2^-1 (K e - f_1R v_ref) with ``jacobians()`` (the one checked above against
    the numeric derivative), and the law takes its Jacobian from there: a changed Jacobian
    changes the law."""
    import wmr_control.control.fbl as fbl

    params = FblParams(wheel_speed_limit=1e6)
    rng = np.random.default_rng(3)
    for _ in range(20):
        pose = Pose(*rng.uniform(-1, 1, 2), rng.uniform(-math.pi, math.pi))
        carrot = CarrotPoint(0, *rng.uniform(-2, 2, 2), *rng.uniform(-0.5, 0.5, 2))
        err = tracking_errors(pose, carrot, params.rho)
        if err.distance < 0.3 or abs(math.cos(err.e_theta)) < 0.2:
            continue
        f_1r, f_2 = jacobians(pose, carrot, R, B)
        rhs = np.array([params.k_l * err.e_l, params.k_theta * err.e_theta]) - np.array(
            f_1r) @ (carrot.vx, carrot.vy)
        out = fbl_law(params, R, B, pose, carrot)
        assert (out.omega_r_ref, out.omega_l_ref) == pytest.approx(
            np.linalg.solve(np.array(f_2), rhs), rel=1e-9)
    real = fbl.jacobians_at

    def doubled_turn(*args):
        f_1r, ((a, a2), (b_r, b_l)) = real(*args)
        mean, half = 0.5 * (b_r + b_l), 0.5 * (b_l - b_r)
        return f_1r, ((a, a2), (mean - 2 * half, mean + 2 * half))

    monkeypatch.setattr(fbl, "jacobians_at", doubled_turn)
    # the compiled law took jacobians_at in when it was compiled: its Python source looks the
    # (changed) name up at each call
    monkeypatch.setattr(fbl, "fbl_kernel", fbl.fbl_kernel.py_func)
    changed = fbl_law(params, R, B, pose, carrot)
    assert changed.omega_r_ref - changed.omega_l_ref == pytest.approx(
        0.5 * (out.omega_r_ref - out.omega_l_ref), rel=1e-9)


def test_a_gap_below_the_minimum_distance_names_the_nodes_keys():
    """The node's parameters are ``rho`` and ``min_distance`` (no ``fbl.`` prefix there)."""
    from wmr_control.base.spec import with_prefix

    with pytest.raises(ParameterError, match=r"^fbl\.rho .* fbl\.min_distance"):
        FblParams(rho=0.005)
    node_group = with_prefix(FblParams, "")
    with pytest.raises(ParameterError, match=r"^rho \(0\.005 m\) .* least min_distance"):
        node_group(rho=0.005)


def _error_rates(pose, carrot, omega_r, omega_l):
    """de_l/dt and de_theta/dt of eq. 10 (kinematic robot: wheels at their references)."""
    f_1r, f_2 = jacobians(pose, carrot, R, B)
    v = (carrot.vx, carrot.vy)
    return tuple(f_1r[i][0] * v[0] + f_1r[i][1] * v[1] + f_2[i][0] * omega_r
                 + f_2[i][1] * omega_l for i in range(2))


def test_the_catch_up_takes_its_share_of_the_headroom_and_the_heading_keeps_eq_14():
    """Robot 0.3 m behind a 0.5 m/s carrot with a small heading error: eq. 13 asks for
    0.5 + 40 * 0.25 m/s, far beyond the 0.8 m/s the wheels allow. The catch-up alone is cut,
    to half the headroom the carrot's 5 rad/s leave (6.5 rad/s with the heading feedback left
    out); then nothing exceeds the limit, so de_theta/dt = K_theta e_theta holds exactly and
    de_l/dt is a share lambda in (0, 1) of K_l e_l. Scaled as one (share 0), the heading row
    is scaled too."""
    params = FblParams()
    pose = Pose(-0.3, 0.0, 0.002)
    carrot = CarrotPoint(0.0, 0.0, 0.0, 0.5, 0.0)
    out = fbl_law(params, R, B, pose, carrot)
    assert out.limited and not out.singular
    assert max(abs(out.omega_r_ref), abs(out.omega_l_ref)) < params.wheel_speed_limit
    de_l, de_theta = _error_rates(pose, carrot, out.omega_r_ref, out.omega_l_ref)
    assert de_theta == pytest.approx(params.k_theta * out.e_theta, rel=1e-9)
    share = de_l / (params.k_l * out.e_l)
    assert 0.0 < share < 1.0
    tiny = -1e-300  # a gain of (almost) nothing: that row's feedback left out
    feed = fbl_law(params.replace({"fbl.k_l": tiny, "fbl.k_theta": tiny}), R, B, pose, carrot)
    catch = fbl_law(params.replace({"fbl.k_theta": tiny}), R, B, pose, carrot)
    feed_peak = max(abs(feed.omega_r_ref), abs(feed.omega_l_ref))
    assert feed_peak == pytest.approx(0.5 / R, rel=1e-2)  # the carrot's 0.5 m/s (and its bearing)
    assert max(abs(catch.omega_r_ref), abs(catch.omega_l_ref)) == pytest.approx(
        feed_peak + 0.5 * (params.wheel_speed_limit - feed_peak), rel=1e-12)
    old = fbl_law(params.replace({"fbl.catch_up_share": 0.0}), R, B, pose, carrot)
    _, de_theta_old = _error_rates(pose, carrot, old.omega_r_ref, old.omega_l_ref)
    assert abs(de_theta_old - params.k_theta * out.e_theta) > 0.1


@settings(max_examples=400, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0),
       st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(0.25, 0.6))
def test_limited_references_keep_the_heading_row_or_sit_on_the_limit(x, y, theta, vx, vy,
                                                                      share):
    """Every output of the law: within the limit; unlimited, eq. 14 exactly (the paper's
    law); limited, either the heading row exact with a catch-up share lambda in [0, 1] (only
    the catch-up cut), or scaled as one onto the limit."""
    params = FblParams(catch_up_share=share)
    pose, carrot = Pose(x, y, theta), CarrotPoint(0.0, 0.0, 0.0, vx, vy)
    out = fbl_law(params, R, B, pose, carrot)
    assume(not out.singular)
    peak = max(abs(out.omega_r_ref), abs(out.omega_l_ref))
    limit = params.wheel_speed_limit
    assert peak <= limit * (1 + 1e-12)
    de_l, de_theta = _error_rates(pose, carrot, out.omega_r_ref, out.omega_l_ref)
    scale = 1.0 + abs(params.k_theta * out.e_theta)
    heading_exact = abs(de_theta - params.k_theta * out.e_theta) <= 1e-9 * scale
    if not out.limited:
        assert heading_exact
        assert de_l == pytest.approx(params.k_l * out.e_l, rel=1e-9, abs=1e-12)
    elif not heading_exact:
        assert peak == pytest.approx(limit, rel=1e-12)
    else:
        lam = de_l / (params.k_l * out.e_l)
        assert -1e-9 <= lam <= 1.0 + 1e-9
