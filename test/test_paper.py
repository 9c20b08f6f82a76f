"""``wmr paper``: the printed equations behind their switch, each claim's verdict and figure, the
report written twice to the same bytes, the committed copy in docs/ current."""

import contextlib
import io
import json
import math
import pathlib
import re

import numpy as np
import pytest

from wmr_control.base.as_printed import AsPrinted
from wmr_control.cli.main import main
from wmr_control.control.fbl import FblParams, _tracking_errors, fbl_law, jacobians
from wmr_control.model.plant import DynamicPlant, Pose, mass_matrix
from wmr_control.model.robot import RobotParams
from wmr_control.paper import figures
from wmr_control.paper.claims import COVERED_M, TURN_MARGIN_S
from wmr_control.paper.experiments import NO_JOLT, PAPER_START, Experiments
from wmr_control.paper.report import build, files
from wmr_control.paths.reference import CarrotPoint, make_path
from wmr_control.sim.config import LoopConfig, SimulationError, loop_config
from wmr_control.sim.loop import run_closed_loop, run_open_loop

REPO = pathlib.Path(__file__).resolve().parents[1]
DOCS = REPO / "docs" / "paper"


# The printed equations, each behind its flag ---------------------------------------------------


def _motor_speed(result, t):
    s = result.series
    return float(s["omega_r"][np.searchsorted(s["t"], t - 1e-9)])


def test_the_printed_back_emf_runs_away_at_the_current_limit():
    """Eq. 5's + sign: the current sits at its limit and the shaft follows J w' = K_t i_max -
    tau_c - b_m w (straight, so no quadratic term), solved exactly from 1 s to 2 s."""
    robot = RobotParams()
    m = robot.motor
    config = loop_config({})
    corrected = run_open_loop(config, 12.0, 12.0, 2.0)
    printed = run_open_loop(config, 12.0, 12.0, 2.0, as_printed=AsPrinted.EQ5_BACK_EMF)
    assert printed.series["i_r"][-1] == pytest.approx(m.current_limit)
    (d00, d01), _ = mass_matrix(robot)
    inertia = d00 + d01  # both shafts at the same speed
    w1 = m.gear_ratio * _motor_speed(printed, 1.0)
    w_inf = (m.torque_constant * m.current_limit - m.coulomb_friction) / m.viscous_friction
    w2 = w_inf + (w1 - w_inf) * math.exp(-m.viscous_friction / inertia)
    assert m.gear_ratio * _motor_speed(printed, 2.0) == pytest.approx(w2, rel=1e-6)
    assert _motor_speed(printed, 2.0) > 50 * _motor_speed(corrected, 2.0)
    # corrected, the steady speed of the armature equations (dead zone and Coulomb friction in)
    steady = ((m.torque_constant * (12.0 - m.dead_zone) - m.armature_resistance
               * m.coulomb_friction) / (m.armature_resistance * m.viscous_friction
                                        + m.torque_constant * m.back_emf_constant))
    assert m.gear_ratio * _motor_speed(corrected, 2.0) == pytest.approx(steady, rel=1e-6)
    assert printed.series["theta"][-1] == pytest.approx(0.0, abs=1e-12)


def test_the_printed_stiction_drives_a_robot_at_rest_backwards():
    """Eq. 5's constant -T_s: at 0 V the shafts settle where T_s - tau_c is balanced by viscous
    friction and the back-EMF's braking current, w = -(T_s - tau_c) / (b_m + K_t K_e / R_a)."""
    m = RobotParams().motor
    config = loop_config({})
    corrected = run_open_loop(config, 0.0, 0.0, 2.0)
    printed = run_open_loop(config, 0.0, 0.0, 2.0, as_printed=AsPrinted.EQ5_STICTION)
    assert np.all(corrected.series["x"] == 0.0)
    braking = m.viscous_friction + m.torque_constant * m.back_emf_constant / m.armature_resistance
    expected = -(m.stiction_torque - m.coulomb_friction) / braking / m.gear_ratio
    assert _motor_speed(printed, 2.0) == pytest.approx(expected, rel=1e-3)
    assert printed.series["x"][-1] < 0.0


def test_the_printed_quadratic_term_breaks_the_mirror_symmetry():
    def end(u_r, u_l, flag):
        s = run_open_loop(loop_config({}), u_r, u_l, 3.0, as_printed=flag).series
        return np.array([s["x"][-1], s["y"][-1], s["theta"][-1]])

    for flag, symmetric in ((AsPrinted.NONE, True), (AsPrinted.EQ6_QUADRATIC, False)):
        a, b = end(24.0, 12.0, flag), end(12.0, 24.0, flag)
        mirror = np.abs(a - b * np.array([1.0, -1.0, -1.0]))
        assert (mirror.max() < 1e-9) == symmetric, (flag, mirror)
    a, b = end(24.0, 12.0, AsPrinted.EQ6_QUADRATIC), end(12.0, 24.0, AsPrinted.EQ6_QUADRATIC)
    assert abs(a[1] + b[1]) > 1e-3  # measured 4.4 mm after 3 s


def test_the_printed_atan_is_off_by_pi_where_the_carrot_is_behind_along_x():
    for c_x, c_y, theta in ((1.0, 0.3, 0.2), (-1.0, 0.3, 2.9), (-0.5, -0.7, -2.0)):
        *_, true = _tracking_errors(0.0, 0.0, theta, c_x, c_y, 0.05, False)
        *_, printed = _tracking_errors(0.0, 0.0, theta, c_x, c_y, 0.05, True)
        off = math.remainder(printed - true, 2 * math.pi)
        assert abs(off) == pytest.approx(0.0 if c_x > 0 else math.pi, abs=1e-12)


def test_the_printed_divisor_is_singular_exactly_at_the_equilibrium():
    """Over e_l the law divides by zero where e_l = 0: no finite reference, and a run that
    starts there (the start without a jolt) stops at t = 0. Elsewhere it is eq. 13 solved with
    eq. 11-12's rows over e_l: f_1R's and f_2's first rows times d / e_l, their d^2 terms times
    (d / e_l)^2, the r / b of f_2 as it is."""
    params = FblParams()
    at_gap = CarrotPoint(0.0, params.rho, 0.0, 0.4, 0.1)  # d = rho: e_l = 0
    out = fbl_law(params, 0.1, 0.5, Pose(0.0, 0.0, 1.4), at_gap, AsPrinted.EQ9_12_E_L)
    assert math.isnan(out.omega_r_ref) and math.isnan(out.omega_l_ref)
    assert math.isfinite(fbl_law(params, 0.1, 0.5, Pose(0.0, 0.0, 1.4), at_gap).omega_r_ref)

    r, b = 0.1, 0.5
    pose, carrot = Pose(0.0, 0.0, 1.2), CarrotPoint(0.0, 0.3, 0.2, 0.4, 0.1)
    f1, f2 = (np.array(m) for m in jacobians(pose, carrot, r, b))
    e_x, e_y, d, e_l, e_theta = _tracking_errors(0.0, 0.0, 1.2, 0.3, 0.2, params.rho, False)
    k1, k2 = d / e_l, (d / e_l) ** 2
    frak_a, frak_b = -f2[0, 0], -0.5 * (f2[1, 0] + f2[1, 1])
    printed_f1 = f1 * np.array([[k1], [k2]])
    printed_f2 = np.array([[-k1 * frak_a, -k1 * frak_a],
                           [-k2 * frak_b - r / b, -k2 * frak_b + r / b]])
    rhs = np.array([params.k_l * e_l, params.k_theta * e_theta]) - printed_f1 @ (0.4, 0.1)
    unlimited = FblParams(wheel_speed_limit=1e6, catch_up_share=0.0)
    got = fbl_law(unlimited, r, b, pose, carrot, AsPrinted.EQ9_12_E_L)
    assert (got.omega_r_ref, got.omega_l_ref) == pytest.approx(
        tuple(np.linalg.solve(printed_f2, rhs)), rel=1e-9)
    corrected = fbl_law(unlimited, r, b, pose, carrot)
    assert abs(corrected.omega_r_ref - got.omega_r_ref) > 0.1  # the two laws differ here
    with pytest.raises(SimulationError) as stopped:
        run_closed_loop(make_path("mixed"), LoopConfig(), 1.0, as_printed=AsPrinted.EQ9_12_E_L)
    assert stopped.value.time == 0.0


def test_the_printed_forms_are_refused_where_they_do_not_belong():
    from wmr_control.base.spec import ParameterError

    with pytest.raises(ParameterError, match="fbl law"):
        run_closed_loop(make_path("line"), loop_config({}, controller="kanayama"), 1.0,
                        as_printed=AsPrinted.EQ8_ATAN)
    with pytest.raises(ParameterError, match="dynamic plant"):
        run_closed_loop(make_path("line"), loop_config({}, plant="kinematic"), 1.0,
                        as_printed=AsPrinted.EQ5_BACK_EMF)


def test_only_the_paper_command_reaches_the_printed_equations():
    """No parameter, node or other command names a flag: the blocks that implement them, the
    loop that passes them through, and wmr_control.paper are the only modules that use one."""
    allowed = {"base/as_printed.py", "model/plant.py", "control/fbl.py", "sim/loop.py"}
    for module in (REPO / "wmr_control").rglob("*.py"):
        rel = module.relative_to(REPO / "wmr_control").as_posix()
        if rel in allowed or rel.startswith("paper/"):
            continue
        assert not re.search(r"AsPrinted|as_printed", module.read_text()), rel
    assert DynamicPlant(RobotParams()).as_printed == AsPrinted.NONE


# The report --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """``wmr paper`` run once: its folder, its --json file and what it printed."""
    out = tmp_path_factory.mktemp("paper")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["paper", "--out", str(out / "report"), "--json", str(out / "r.json"),
                     "--quiet"]) == 0
    return out / "report", out / "r.json", printed.getvalue()


@pytest.fixture(scope="module")
def measured():
    """A second, independent run of every experiment: (experiments, report)."""
    ex = Experiments()
    return ex, build(ex)


def _claim(measured, number):
    return measured[1].claims[number - 1]


def _values(claim, name):
    return next(q.values for q in claim.quantities if q.name == name)


def test_the_report_is_the_same_bytes_twice(written, measured):
    folder, json_file, _ = written
    again = files(measured[1], measured[0])
    assert sorted(p.name for p in folder.iterdir()) == sorted(again)
    for name, data in again.items():
        assert (folder / name).read_bytes() == data, name
    assert json_file.read_bytes() == again["report.json"]
    for name in re.findall(r"!\[[^]]*\]\(([^)]+)\)", again["report.md"].decode()):
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_cli_prints_one_line_per_claim(written):
    doc = json.loads(written[1].read_text())
    lines = written[2].splitlines()
    assert [c["number"] for c in doc["claims"]] == [1, 2, 3, 4, 5, 6]
    for claim, line in zip(doc["claims"], lines, strict=False):
        assert line.startswith(f"claim {claim['number']} ({claim['figure']}): "
                               f"{claim['verdict']}: ")
    assert sum(line.startswith("erratum ") for line in lines) == len(doc["errata"]) == 5
    assert lines[-1] == f"report: {written[0] / 'report.md'} (10 figures beside it)"


@pytest.mark.parametrize("args, words", [
    (["--out", ""], "--out: empty folder name"),
    (["--out", "FILE"], "not a directory"),
    (["--out", "missing/deeper"], "no such directory"),
    (["--out", "D", "--json", "D/report.md"], "is --out D or one of the files it gets"),
    (["--out", "D", "--json", "D/fig7_paper_start.png"], "or one of the files"),
    (["--out", "new", "--json", "new"], "is --out new or one of the files it gets"),
])
def test_bad_outputs_are_refused_in_one_line_before_anything_runs(tmp_path, monkeypatch,
                                                                    capsys, args, words):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("kept")
    (tmp_path / "D").mkdir()
    assert main(["paper", *args]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1
    assert (tmp_path / "FILE").read_text() == "kept"
    assert list((tmp_path / "D").iterdir()) == []


def test_claim_1_every_path_tracked_and_the_circle_cut_as_the_geometry_says(measured):
    claim = _claim(measured, 1)
    assert claim.verdict == "holds"
    for path in ("circle", "mixed", "lemniscate"):
        assert max(_values(claim, f"{path}: cross-track max, settled").values()) < 5.0  # mm
    assert max(_values(claim, "square: cross-track max, settled").values()) < 50.0
    radius, rho = make_path("circle").radius, FblParams().rho
    cut = radius - math.sqrt(radius ** 2 - rho ** 2)  # 0.625 mm
    for value in _values(claim, "circle: cross-track RMS, settled").values():
        assert value == pytest.approx(1e3 * cut, rel=0.01)


def test_claim_2_a_transient_from_the_papers_start_only(measured):
    claim = _claim(measured, 2)
    assert claim.verdict == "holds"
    transient = _values(claim, "transient: time until abs(e_l) stays within 1 mm, no "
                        "reference limited")
    assert 0.1 < transient[PAPER_START.key] < 1.0  # measured 0.295 s
    assert transient[NO_JOLT.key] == 0.0
    never_reversed = _values(claim, "least wheel speed, first second")
    assert min(never_reversed.values()) >= 0.0


def test_claim_3_the_controller_acts_at_the_turns_the_paper_names(measured):
    claim = _claim(measured, 3)
    assert claim.verdict == "holds"
    turns = _values(claim, f"{PAPER_START.key}: curvature peak")
    assert list(turns.values()) == pytest.approx([5.0, 15.0, 25.0, 35.0], abs=0.005)
    effort = _values(claim, f"{PAPER_START.key}: steering effort abs(u_r - u_l) peak")
    for k, t in turns.items():
        assert abs(effort[k] - t) <= TURN_MARGIN_S


def test_claim_4_the_errors_converge_and_the_residual_is_the_geometrys(measured):
    claim = _claim(measured, 4)
    assert claim.verdict == "does not hold"
    for start in (PAPER_START.key, NO_JOLT.key):
        assert _values(claim, "e_l RMS, settled (dynamic plant)")[start] < 50.0  # um
        predicted = _values(claim, "cross-track RMS, settled: predicted, R - sqrt(R^2 - rho^2) "
                            "~ rho^2 kappa / 2")[start]
        assert _values(claim, "cross-track RMS, settled: measured")[start] == pytest.approx(
            predicted, rel=0.1)  # measured 3 % apart
        improved = _values(claim, "cross-track RMS, settled: measured, improved law")[
            f"{start}, improved law"]
        assert improved < predicted / 50
    printed = _values(claim, "e_l RMS, settled, eq. 9-12 as printed (over e_l; none where the "
                      "run stopped)")
    assert printed[PAPER_START.key] > 1e3  # um: no convergence as printed
    assert math.isnan(printed[NO_JOLT.key])  # stopped at t = 0


def _largest_cut(path_name, rho):
    """The largest R - sqrt(R^2 - rho^2) along the path, from its own curvature (one period of
    its samples): the geometry's bound on the robot's distance from it."""
    path = make_path(path_name)
    _, _, vx, vy, omega = path.sample_many(np.linspace(0.0, path.period, 20001)).T
    radius = 1.0 / np.max(np.abs(omega) / np.hypot(vx, vy))
    return radius - math.sqrt(radius ** 2 - rho ** 2)


def test_claim_5_the_lemniscate_completely_covered(measured):
    claim = _claim(measured, 5)
    assert claim.verdict == "holds"
    bound = _largest_cut("lemniscate", FblParams().rho)  # 2.40 mm
    for value in _values(claim, "largest distance from the path to the robot's trace").values():
        assert 0.9 * 1e3 * bound < value < 1e3 * min(bound * 1.05, COVERED_M)  # 2.37 mm


def test_claim_6_an_error_present_and_steady_over_eight_cycles(measured):
    """The error present is the geometry's: the settled cross-track RMS is the cut the
    carrot's curvature predicts, sample by sample (measured 1.199 mm against 1.24)."""
    from wmr_control.paper.claims import predicted_cut

    claim = _claim(measured, 6)
    assert claim.verdict == "holds"
    first = _values(claim, "e_l RMS, first cycle (settled part)")
    last = _values(claim, "e_l RMS, eighth cycle")
    for start in first:
        assert last[start] == pytest.approx(first[start], rel=0.1)
    for start in (PAPER_START, NO_JOLT):
        run = measured[0].run("lemniscate", start)
        late = run.series["t"] >= run.metrics["settle_s"]
        predicted = 1e3 * float(np.sqrt(np.mean(predicted_cut(run)[late] ** 2)))
        assert _values(claim, "cross-track RMS, settled")[start.key] == pytest.approx(
            predicted, rel=0.1)


def test_every_erratum_shown_does_what_its_equation_says(measured):
    demos = {d.flag: d for d in measured[1].demos}
    assert set(demos) == {f.name for f in AsPrinted if f}

    def values(flag, name):
        return next(q.values for q in demos[flag].quantities if q.name.endswith(name))

    emf = values("EQ5_BACK_EMF", "wheel speed at t = 2 s")
    assert emf["as printed"] > 50 * emf["corrected"]
    stiction = values("EQ5_STICTION", "x after 2 s")
    assert stiction["corrected"] == 0.0 and stiction["as printed"] < 0.0
    mirror = values("EQ6_QUADRATIC", "|y_a + y_b|")
    assert mirror["corrected"] < 1e-6 < 1.0 < mirror["as printed"]  # mm
    atan = values("EQ8_ATAN", "cross-track max, settled")
    assert atan["as printed"] > 5 * atan["corrected"]
    stopped = values("EQ9_12_E_L", f"{NO_JOLT.key}: the run stopped (not finite) at")
    assert stopped["as printed"] == 0.0 and math.isnan(stopped["corrected"])


# The figures: what each plots is the run's own data ---------------------------------------------


def test_fig7_has_the_papers_six_panels_of_the_runs_signals(measured):
    ex = measured[0]
    run = ex.run("mixed", PAPER_START)
    fig = figures.fig7(run)
    titles = [ax.get_title() for ax in fig.axes]
    assert [t[:3] for t in titles] == ["(a)", "(b)", "(c)", "(d)", "(e)", "(f)"]
    for ax, (_, keys, _) in zip(fig.axes, figures.FIG7_PANELS, strict=True):
        for line, key in zip(ax.lines, keys, strict=True):
            assert np.array_equal(line.get_xdata(), run.series["t"])
            assert np.array_equal(line.get_ydata(), run.series[key])
    figures.png_bytes(fig)


def test_fig5_fig6_and_fig8_draw_the_exact_path_and_the_robot(measured):
    ex = measured[0]
    runs = [ex.run(p, NO_JOLT) for p in ("line", "circle", "square", "mixed", "lemniscate")]
    fig = figures.fig5(runs)
    for ax, run in zip(fig.axes, runs, strict=False):
        path, robot = ax.lines
        assert path.get_color() == "red" and robot.get_color() == "blue"
        assert np.array_equal(path.get_xydata(), run.exact)
        assert np.array_equal(robot.get_xdata(), run.series["x"])
    figures.png_bytes(fig)
    for fig, run in ((figures.fig6(runs[3]), runs[3]), (figures.fig8(runs[4]), runs[4])):
        path, robot = fig.axes[0].lines
        assert np.array_equal(path.get_xydata(), run.exact)
        assert np.array_equal(robot.get_ydata(), run.series["y"])
        figures.png_bytes(fig)


def test_fig9_plots_e_l_whole_and_settled(measured):
    run = measured[0].run("lemniscate", PAPER_START)
    fig = figures.fig9(run)
    whole, settled = (ax.lines[0] for ax in fig.axes)
    assert np.array_equal(whole.get_ydata(), run.series["e_l"])
    assert settled.get_xdata()[0] >= run.metrics["settle_s"]
    assert np.max(np.abs(settled.get_ydata())) == pytest.approx(run.metrics["e_l_max_settled_m"])
    figures.png_bytes(fig)


# The committed copy -------------------------------------------------------------------------------


NUMBER = re.compile(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?")


def _numbers(value):
    if isinstance(value, dict):
        return [n for v in value.values() for n in _numbers(v)]
    if isinstance(value, list):
        return [n for v in value for n in _numbers(v)]
    return [value] if isinstance(value, float) else []


def test_the_committed_report_is_todays(written):
    """docs/paper is ``wmr paper --out docs/paper`` of this code: the same text once numbers are
    masked, and the same numbers to 1e-3 (the last digits may differ on another CPU), every
    figure it shows there."""
    fresh = (written[0] / "report.md").read_text()
    text = (DOCS / "report.md").read_text()
    assert NUMBER.sub("#", text) == NUMBER.sub("#", fresh)
    doc = json.loads((DOCS / "report.json").read_text())
    now = json.loads((written[0] / "report.json").read_text())
    assert [c["verdict"] for c in doc["claims"]] == [c["verdict"] for c in now["claims"]]
    assert _numbers(doc) == pytest.approx(_numbers(now), rel=1e-3, nan_ok=True)
    for name in re.findall(r"!\[[^]]*\]\(([^)]+)\)", text):
        assert (DOCS / name).is_file(), name
    assert "docs/paper/report.md" in (REPO / "README.md").read_text()
