"""What the paper's equations as printed would have done, next to their corrections.

Each demonstration runs one experiment twice, with the corrected model or law and with one
``AsPrinted`` flag (``base.as_printed``: the printed equation put back in the one implementation
of its block, nowhere else reachable), and measures the difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmr_control.base.as_printed import AsPrinted
from wmr_control.paper.claims import Quantity
from wmr_control.paper.experiments import NO_JOLT, PAPER_START, Experiments, Run
from wmr_control.sim.config import LoopConfig, SimulationError, loop_config
from wmr_control.sim.loop import RunResult, run_open_loop

CORRECTED, PRINTED = "corrected", "as printed"
OPEN_LOOP_V = 12.0  # V on both motors: the back-EMF and stiction demonstrations
MIRROR_V = (24.0, 12.0)  # V (u_r, u_l), then swapped: the eq. 6 demonstration


@dataclass(frozen=True)
class Demo:
    """One erratum shown: the equation, both forms, the experiment, what was measured."""

    equation: str
    flag: str
    printed: str
    corrected: str
    experiment: str
    quantities: list[Quantity]
    outcome: str


def _open_loop(u_r: float, u_l: float, duration: float, as_printed: AsPrinted
               ) -> RunResult | str:
    try:
        return run_open_loop(loop_config({}), u_r, u_l, duration, as_printed=as_printed)
    except SimulationError as exc:
        return str(exc)


def _at(result: RunResult, key: str, t: float) -> float:
    s = result.series
    return float(s[key][np.searchsorted(s["t"], t - 1e-9)])


def back_emf() -> Demo:
    config = loop_config({})
    steady = corrected_steady_speed(config, OPEN_LOOP_V)
    runs = {CORRECTED: _open_loop(OPEN_LOOP_V, OPEN_LOOP_V, 2.0, AsPrinted.NONE),
            PRINTED: _open_loop(OPEN_LOOP_V, OPEN_LOOP_V, 2.0, AsPrinted.EQ5_BACK_EMF)}
    quantities = [Quantity(f"wheel speed at t = {t:g} s", "rad/s",
                           {k: _at(r, "omega_r", t) if isinstance(r, RunResult) else math.nan
                            for k, r in runs.items()}) for t in (0.1, 0.5, 1.0, 2.0)]
    quantities.append(Quantity("armature current at t = 2 s", "A",
                               {k: _at(r, "i_r", 2.0) if isinstance(r, RunResult) else math.nan
                                for k, r in runs.items()}))
    printed = runs[PRINTED]
    growth = (_at(printed, "omega_r", 2.0) - _at(printed, "omega_r", 1.0)
              if isinstance(printed, RunResult) else math.nan)
    return Demo(
        "eq. 5-6, back-EMF", AsPrinted.EQ5_BACK_EMF.name,
        "+ K_t K_e / (L_a s + R_a) omega_m", "- K_t K_e / (L_a s + R_a) omega_m",
        f"The plant alone, {OPEN_LOOP_V:g} V on both motors from rest for 2 s",
        quantities,
        f"Corrected, the wheels settle at {steady:.4f} rad/s, (K_t (u - u_dz) - R_a tau_c) / "
        f"(R_a b_m + K_t K_e) / N with the drive's dead zone u_dz and Coulomb friction tau_c. As "
        f"printed the back-EMF adds to the voltage: the faster the motor turns, the more current "
        f"it draws; the current sits at its limit and the speed grows by {growth:.1f} rad/s "
        f"every second, far past the motor's rating: a motor that runs away under a constant "
        f"voltage. (The slope is the current limit's: the model's drive holds the current at "
        f"its limit whatever armature voltage that takes, beyond the supply's here; without "
        f"the limit the speed grows exponentially.)")


def stiction() -> Demo:
    runs = {CORRECTED: _open_loop(0.0, 0.0, 2.0, AsPrinted.NONE),
            PRINTED: _open_loop(0.0, 0.0, 2.0, AsPrinted.EQ5_STICTION)}

    def travelled(r: RunResult | str) -> float:
        if not isinstance(r, RunResult):
            return math.nan
        return float(r.series["x"][-1])

    quantities = [
        Quantity("x after 2 s", "mm", {k: 1e3 * travelled(r) for k, r in runs.items()}),
        Quantity("wheel speed at t = 2 s", "rad/s",
                 {k: _at(r, "omega_r", 2.0) if isinstance(r, RunResult) else math.nan
                  for k, r in runs.items()})]
    return Demo(
        "eq. 5-6, stiction", AsPrinted.EQ5_STICTION.name,
        "- T_s, always (a constant torque)",
        "Karnopp stick-slip: held at rest up to the breakaway torque T_s",
        "The plant alone at rest, 0 V on both motors for 2 s", quantities,
        f"Corrected, a robot at rest with no voltage stays at rest. As printed the constant "
        f"-T_s drives it backwards by itself: {-1e3 * travelled(runs[PRINTED]):.2f} mm in 2 s, "
        f"rolling on at the speed where T_s less the Coulomb friction is balanced by viscous "
        f"friction and the back-EMF's braking current.")


def quadratic() -> Demo:
    quantities = []
    asymmetry = {}
    for label, flag in ((CORRECTED, AsPrinted.NONE), (PRINTED, AsPrinted.EQ6_QUADRATIC)):
        left_turn = _open_loop(*MIRROR_V, 3.0, flag)
        right_turn = _open_loop(*reversed(MIRROR_V), 3.0, flag)
        if isinstance(left_turn, RunResult) and isinstance(right_turn, RunResult):
            a, b = left_turn.series, right_turn.series
            asymmetry[label] = (abs(a["x"][-1] - b["x"][-1]), abs(a["y"][-1] + b["y"][-1]),
                                abs(a["theta"][-1] + b["theta"][-1]))
        else:
            asymmetry[label] = (math.nan,) * 3
    for j, (name, unit, scale) in enumerate((("|x_a - x_b|", "mm", 1e3),
                                             ("|y_a + y_b|", "mm", 1e3),
                                             ("|theta_a + theta_b|", "mrad", 1e3))):
        quantities.append(Quantity(f"mirror error after 3 s: {name}", unit,
                                   {k: scale * v[j] for k, v in asymmetry.items()}))
    return Demo(
        "eq. 6, quadratic term", AsPrinted.EQ6_QUADRATIC.name,
        "left motor: (omega_ml^2 - omega_mr omega_ml), copied from eq. 5",
        "left motor: (omega_mr^2 - omega_mr omega_ml), by the symmetry of eq. 4",
        f"The plant alone from rest: (u_r, u_l) = ({MIRROR_V[0]:g}, {MIRROR_V[1]:g}) V, then the "
        "mirror image (swapped), 3 s each: a symmetric robot ends in mirrored poses",
        quantities,
        f"Corrected, the two turns are mirror images to round-off "
        f"({asymmetry[CORRECTED][1] * 1e3:.2g} mm). As printed the left wheel sees the right "
        f"wheel's centripetal load, so a left turn and a right turn differ: "
        f"{asymmetry[PRINTED][1] * 1e3:.1f} mm apart in y after 3 s.")


def reversing(run: Run) -> float:
    """The share of a run's samples with the robot driving backwards (mean wheel speed < 0)."""
    if not run.ok:
        return math.nan
    return float(np.mean(run.series["omega_r"] + run.series["omega_l"] < 0.0))


def corrected_steady_speed(config: LoopConfig, u: float) -> float:
    """The corrected motor's steady wheel speed under ``u`` on both motors, driving straight
    [rad/s]: ``(K_t (u - u_dz) - R_a tau_c) / (R_a b_m + K_t K_e) / N``."""
    m = config.robot.motor
    return ((m.torque_constant * (u - m.dead_zone) - m.armature_resistance * m.coulomb_friction)
            / (m.armature_resistance * m.viscous_friction
               + m.torque_constant * m.back_emf_constant) / m.gear_ratio)


def _closed(ex: Experiments, path: str, start, flag: AsPrinted) -> dict[str, Run]:
    return {CORRECTED: ex.run(path, start), PRINTED: ex.run(path, start, as_printed=flag)}


def _closed_quantities(runs: dict[str, Run], start_label: str) -> list[Quantity]:
    def value(r: Run, key: str, scale: float) -> float:
        return scale * r.metrics[key] if r.ok else math.nan

    return [
        Quantity(f"{start_label}: cross-track max, settled", "mm",
                 {k: value(r, "cross_track_max_settled_m", 1e3) for k, r in runs.items()}),
        Quantity(f"{start_label}: e_l RMS, settled", "mm",
                 {k: value(r, "e_l_rms_settled_m", 1e3) for k, r in runs.items()}),
        Quantity(f"{start_label}: references at the limit (whole run)", "%",
                 {k: value(r, "reference_saturation_share", 100) for k, r in runs.items()}),
        Quantity(f"{start_label}: the run stopped (not finite) at", "s",
                 {k: r.stopped_at for k, r in runs.items()}),
    ]


def _what(run: Run) -> str:
    if not run.ok:
        return f"stops: {run.error.split(': no result')[0]}"
    return (f"cross-track max {1e3 * run.metrics['cross_track_max_settled_m']:.1f} mm settled, "
            f"references at the limit {100 * run.metrics['reference_saturation_share']:.1f} % "
            "of the time")


def atan(ex: Experiments) -> Demo:
    runs = _closed(ex, "lemniscate", PAPER_START, AsPrinted.EQ8_ATAN)
    return Demo(
        "eq. 8, heading error", AsPrinted.EQ8_ATAN.name, "tan^-1(e_y / e_x) - theta",
        "atan2(e_y, e_x) - theta, wrapped to (-pi, pi]",
        "The closed loop on the lemniscate, the paper's start (its first half cycle runs "
        "towards +x, then the path turns back towards -x)",
        [*_closed_quantities(runs, PAPER_START.key),
         Quantity(f"{PAPER_START.key}: driving backwards (mean wheel speed below 0)", "%",
                  {k: 100 * reversing(r) for k, r in runs.items()})],
        f"Corrected: {_what(runs[CORRECTED])}. As printed, tan^-1 only spans (-pi/2, pi/2): "
        f"once the carrot is behind the robot along x (e_x < 0, the path heading back) the "
        f"bearing is off by pi, so the law sees the carrot behind itself and drives "
        f"tail-first after it ({100 * reversing(runs[PRINTED]):.0f} % of the run backwards): "
        f"{_what(runs[PRINTED])}.")


def divisor(ex: Experiments) -> Demo:
    quantities = []
    outcomes = []
    for start in (PAPER_START, NO_JOLT):
        runs = _closed(ex, "mixed", start, AsPrinted.EQ9_12_E_L)
        quantities += _closed_quantities(runs, start.key)
        outcomes.append(f"from {start.key}, {_what(runs[PRINTED])}")
    return Demo(
        "eq. 9-12, derivatives of the errors", AsPrinted.EQ9_12_E_L.name,
        "divided by e_l and e_l^2", "divided by d and d^2 (d = e_l + rho, the distance)",
        "The closed loop on the mixed path from both starts", quantities,
        "Corrected, eq. 14 holds exactly and both starts track (claims 2 and 4). As printed "
        "f_2 carries 1/e_l: the law is singular exactly at its equilibrium e_l = 0, and the "
        "errors it imposes are not the ones the robot has (de_l/dt = K_l e_l^2 / d instead of "
        "K_l e_l): " + "; ".join(outcomes) + ".")


def all_demos(ex: Experiments) -> list[Demo]:
    """Every erratum that can be simulated, shown."""
    return [back_emf(), stiction(), quadratic(), atan(ex), divisor(ex)]
