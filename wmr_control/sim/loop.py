"""The closed loop of Fig. 4: carrot -> FBL (eq. 8-13) -> PID (eq. 15) -> plant (eq. 1-6).

:class:`ClosedLoop` owns one instance of each block and advances them by one inner-loop period.
The ROS nodes call the same blocks one each (``Path.sample``, ``fbl_law``,
``WheelSpeedPid.update``, ``DynamicPlant.advance``) with the same ordering: the controllers see
the state at ``t`` and their output is held over ``[t, t + T)``.

``wmr simulate`` (:func:`run_closed_loop`) runs the FBL law on the dynamic plant in the compiled
loop :func:`fbl_dynamic_loop`, which calls the blocks' own compiled functions (``fbl_kernel``,
``pid_step``, ``plant_advance``; the carrot, open loop, from ``carrots_at`` for all steps at
once); everything else (the other outer loops, the kinematic plant, sensor noise, lost
messages, the outer loop on the wheel odometry) loops over :meth:`ClosedLoop.step`, which calls
the same functions one at a time.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from wmr_control.analysis import SETTLE_S
from wmr_control.analysis.metrics import odometry_metrics, tracking_metrics
from wmr_control.analysis.series import COLUMNS
from wmr_control.base.as_printed import AsPrinted
from wmr_control.base.jit import ensure_loaded, kernel, load_blocks
from wmr_control.base.spec import (
    ParameterError,
    ratio,
)
from wmr_control.control.fbl import FblOutput, fbl_kernel, fbl_law
from wmr_control.control.outer_laws import (
    outer_law,
)
from wmr_control.control.pid import WheelSpeedPid, pid_step
from wmr_control.model.odometry import WheelOdometry
from wmr_control.model.plant import (
    P_GEAR,
    S_I_L,
    S_I_R,
    S_THETA,
    S_W_L,
    S_W_R,
    S_X,
    S_Y,
    DynamicPlant,
    KinematicPlant,
    Pose,
    pack_state,
    plant_advance,
    state_finite,
    unpack_state,
)
from wmr_control.model.sensors import SensorNoise
from wmr_control.paths.clock import (
    CornerSchedule,
    carrot_at,
    carrots_at,
    time_ahead,
)
from wmr_control.paths.reference import CarrotPoint, Path
from wmr_control.sim.config import Faults, LoopConfig, SimulationError, check_run_cost

#: the AsPrinted flags of the FBL law and of the dynamic plant
LAW_PRINTED = AsPrinted.EQ8_ATAN | AsPrinted.EQ9_12_E_L
PLANT_PRINTED = AsPrinted.EQ5_BACK_EMF | AsPrinted.EQ5_STICTION | AsPrinted.EQ6_QUADRATIC


def outer_loop(config: LoopConfig, pose: Pose, carrot: CarrotPoint,
               as_printed: AsPrinted = AsPrinted.NONE) -> FblOutput:
    """The selected outer loop (``config.controller``) at one sample."""
    c = config.robot.chassis
    if as_printed & LAW_PRINTED:
        return fbl_law(config.fbl, c.wheel_radius, c.track_width, pose, carrot, as_printed)
    return outer_law(config.controller, config, c.wheel_radius, c.track_width, pose, carrot)


def make_plant(config: LoopConfig, pose: Pose, as_printed: AsPrinted = AsPrinted.NONE
               ) -> DynamicPlant | KinematicPlant:
    if config.plant == "dynamic":
        return DynamicPlant(config.robot, config.sim.physics_dt, pose, as_printed,
                            config.surface)
    return KinematicPlant(config.robot, config.sim.physics_dt, pose)


def _check_printed(config: LoopConfig, as_printed: AsPrinted) -> None:
    """The printed forms belong to the FBL law and the dynamic plant: refused elsewhere."""
    if as_printed & LAW_PRINTED and config.controller != "fbl":
        raise ParameterError(f"{as_printed!r}: eq. 8-12 as printed are the fbl law's, not "
                             f"{config.controller}'s")
    if as_printed & PLANT_PRINTED and config.plant != "dynamic":
        raise ParameterError(f"{as_printed!r}: eq. 5-6 as printed are the dynamic plant's")


class ClosedLoop:
    """One robot, its two controllers and its carrot, advanced one inner period at a time;
    ``as_printed``: the paper's printed equations instead of their corrections (``wmr paper``'s
    demonstrations only)."""

    def __init__(self, path: Path, config: LoopConfig, faults: Faults | None = None,
                 as_printed: AsPrinted = AsPrinted.NONE) -> None:
        _check_printed(config, as_printed)
        self.path = path
        self.config = config
        self.as_printed = as_printed
        self.faults = faults or Faults()
        robot = config.robot
        plant_config = config
        if self.faults.plant:
            plant_config = dataclasses.replace(config, robot=robot.replace(self.faults.plant))
        self._plant_config = plant_config
        start = config.initial.resolve(path)
        self.plant = make_plant(plant_config, start, as_printed)
        c = robot.chassis
        #: what the outer loop sees where ``config.feedback`` is ``wheel_odom``: the plant's
        #: wheel angles dead-reckoned from the start with the controllers' robot (as diff_drive
        #: does for ``wheel_odom``); None: the plant's pose
        self.odometry = (WheelOdometry(c.wheel_radius, c.track_width,
                                       Pose(start.x, start.y, start.theta))
                         if config.feedback == "wheel_odom" else None)
        self.pid = WheelSpeedPid(config.pid, config.pid.output_limit(robot.motor.supply_voltage))
        self.fbl_every = ratio(config.fbl.period, config.pid.period, "1 / fbl.rate", "pid.period")
        #: path time of the carrot at t = 0: ``initial.lead`` ahead of the start (the carrot node's
        #: ``lead`` does the same)
        self.lead_time = time_ahead(path, 0.0, config.initial.lead, path.duration)
        #: the carrot slowing at corners (``corner.*``; the carrot node builds the same)
        self.corners = (CornerSchedule(path, config.corner, path.duration)
                        if config.corner.min_radius > 0 else None)
        self.tick = 0
        self.t = 0.0
        self.fbl_out: FblOutput | None = None
        self._noise = SensorNoise(self.faults.noise)
        self._rng = np.random.default_rng(self.faults.seed)
        self._seen: tuple[Pose, float, float] | None = None  # the controllers' last sample
        #: the samples measured but not yet seen (``faults.latency`` periods of delay)
        self._in_flight: deque[tuple[Pose, float, float]] = deque(maxlen=self.faults.latency + 1)
        self._command = (0.0, 0.0)  # what the plant applies (kept when a command is lost)
        #: disturbances (``disturbances.py``): the supply sagging to this voltage, a wheel
        #: ("right" / "left") held still by hand
        self.supply_cap = math.inf
        self.held_wheel = ""
        noise = self.faults.noise
        #: whether :func:`run_closed_loop` runs this loop compiled (:func:`fbl_dynamic_loop`):
        #: the FBL law on the dynamic plant on its own pose, without sensor noise, lost
        #: messages or latency
        self.compiled = (config.controller == "fbl" and isinstance(self.plant, DynamicPlant)
                         and self.odometry is None
                         and not self.faults.drop_share and not self.faults.latency and not (
                             noise.position_std or noise.heading_std or noise.wheel_speed_std))

    def _measure(self) -> tuple[Pose, float, float]:
        """What the controllers see: the state (its pose, or the wheel odometry's, which
        integrates every sample) with sensor noise, ``faults.latency`` periods late, or the
        last sample seen if this one is lost."""
        f = self.faults
        p = self.plant.state.pose
        if self.odometry is not None:
            s = self.plant.state
            self.odometry.update(round(self.t * 1e9), s.wheel_angle_r, s.wheel_angle_l)
            p = self.odometry.pose
        if self._seen is not None and f.drop_share and self._rng.random() < f.drop_share:
            return self._seen
        w_r, w_l = self.plant.wheel_speeds
        if f.noise.position_std or f.noise.heading_std or f.noise.wheel_speed_std:
            p = Pose(*self._noise.pose(p.x, p.y, p.theta))
            w_r, w_l = self._noise.wheel_speeds(self.plant.wheel_speeds)
        self._in_flight.append((p, w_r, w_l))
        self._seen = self._in_flight[0]  # the oldest: measured latency periods ago (or the first)
        return self._seen

    def step(self) -> tuple[float, ...]:
        """Run one inner period and return the row (``COLUMNS``) describing its start."""
        cfg = self.config
        t = self.tick * cfg.pid.period
        self.t = t
        state = self.plant.state
        carrot: CarrotPoint = carrot_at(self.path, t, t, self.lead_time, cfg.initial.ramp,
                                        self.corners)
        seen_pose, seen_r, seen_l = self._measure()
        if self.fbl_out is None or self.tick % self.fbl_every == 0:
            self.fbl_out = outer_loop(cfg, seen_pose, carrot, self.as_printed)
        out = self.fbl_out
        omega_r, omega_l = self.plant.wheel_speeds
        if isinstance(self.plant, DynamicPlant):
            u_r, u_l = self.pid.update(out.omega_r_ref, out.omega_l_ref, seen_r, seen_l)
            cmd = (u_r, u_l)
        else:
            u_r = u_l = 0.0
            cmd = (out.omega_r_ref, out.omega_l_ref)
        f = self.faults
        if not (f.drop_share and self._rng.random() < f.drop_share):
            self._command = cmd
        cmd = self._command
        if f.dead_motor:
            cmd = (0.0, cmd[1]) if f.dead_motor == "right" else (cmd[0], 0.0)
        pose = state.pose
        row = (t, pose.x, pose.y, pose.theta, carrot.x, carrot.y, carrot.vx, carrot.vy, out.e_l,
               out.e_theta, out.omega_r_ref, out.omega_l_ref, omega_r, omega_l, u_r, u_l,
               state.current_r, state.current_l, float(out.singular), float(out.limited))
        if self.supply_cap < math.inf:
            cap = self.supply_cap
            cmd = (min(max(cmd[0], -cap), cap), min(max(cmd[1], -cap), cap))
        self.plant.advance(cmd[0], cmd[1], cfg.pid.period)
        if self.held_wheel and isinstance(self.plant, DynamicPlant):
            held = self.plant.state
            if self.held_wheel == "right":
                held.motor_speed_r = 0.0
            else:
                held.motor_speed_l = 0.0
        self.tick += 1
        return row

    def place(self, pose: Pose) -> None:
        """The robot put down at ``pose``, at rest (RViz's 2D Pose Estimate, sim_plant's
        ``initialpose`` and ``~/reset``): the controllers carry on, the wheel odometry too,
        from where it was (it does not know: re-anchored at the new wheel angles), and the
        plant's time (the surface's timed patches)."""
        time_now = self.plant.state.time
        self.plant = make_plant(self._plant_config, pose, self.as_printed)
        self.plant.state.time = time_now
        if self.odometry is not None:
            self.odometry.reset(self.odometry.pose)


def _diverged(t: float, why: str = "") -> SimulationError:
    error = SimulationError(
        f"the simulation stopped being finite at t = {t:.6g} s{f' ({why})' if why else ''}: no "
        "result; the parameters are beyond what the model can integrate")
    error.time = t
    return error


def _state_finite(plant: DynamicPlant | KinematicPlant) -> bool:
    return state_finite(pack_state(plant.state))


@dataclass
class RunResult:
    """A finished run: the time series (``COLUMNS``), the plant's own energy count and the
    energy its wheels dissipated sliding on the floor (0 where they do not slip)."""

    series: dict[str, np.ndarray]
    energy_j: float
    wall_time: float
    slip_energy_j: float = 0.0


def run_closed_loop(path: Path, config: LoopConfig, duration: float,
                    progress: Callable[[float], None] | None = None,
                    faults: Faults | None = None, *,
                    as_printed: AsPrinted = AsPrinted.NONE) -> RunResult:
    """Simulate ``duration`` seconds; ``progress(fraction)`` is called about every 10 %.

    The cost is checked first (:func:`check_run_cost`); a state that stops being finite raises
    :class:`SimulationError` (never a result with NaN in it). ``as_printed``: see
    :class:`ClosedLoop`."""
    check_run_cost(config, duration)
    loop = ClosedLoop(path, config, faults, as_printed)
    steps = int(round(duration / config.pid.period)) + 1
    data = np.empty((steps, len(COLUMNS)))
    if loop.compiled:  # the blocks the run calls, loaded before its clock starts
        carrots_at(path, np.zeros(1), loop.lead_time, config.initial.ramp, loop.corners)
        ensure_loaded(fbl_dynamic_loop)
    else:  # a run step by step calls many
        load_blocks()
    start = time.perf_counter()
    every = max(steps // 10, 1)
    if loop.compiled:
        _run_compiled(loop, data, every, progress)
        wall = time.perf_counter() - start
        return RunResult(_columns(data), loop.plant.energy, wall, loop.plant.state.slip_energy)
    for k in range(steps):
        try:
            row = loop.step()
        except (ValueError, ArithmeticError) as exc:  # a non-finite input met a check
            raise _diverged(loop.t, str(exc)) from None
        if not (math.isfinite(sum(row)) and _state_finite(loop.plant)):
            raise _diverged(loop.t)
        data[k] = row
        if progress is not None and k % every == every - 1:
            progress((k + 1) / steps)
    wall = time.perf_counter() - start
    return RunResult(_columns(data), loop.plant.energy, wall, loop.plant.state.slip_energy)


def _columns(data: np.ndarray) -> dict[str, np.ndarray]:
    """The rows of a run as one contiguous array per column (``COLUMNS``): what the metrics
    and the writers read column by column."""
    by_column = np.ascontiguousarray(data.T)
    return {c: by_column[j] for j, c in enumerate(COLUMNS)}


# Why the compiled loop stopped (its second return value).
_FINE, _PID_R, _PID_L, _COMMAND_R, _COMMAND_L, _NOT_FINITE = range(6)
_WHY = {_PID_R: "PID error must be finite, got {}", _PID_L: "PID error must be finite, got {}",
        _COMMAND_R: "u_r must be finite, got {}", _COMMAND_L: "u_l must be finite, got {}"}


@kernel("(f8[:, ::1], i8, i8, f8[:, ::1], f8, i8, f8[::1], f8[::1], f8[::1], f8[::1], i8, "
        "f8[::1], f8[::1], f8[:, :, :, ::1], f8[::1], f8[:, ::1], i8, i8, i8)")
def fbl_dynamic_loop(data: np.ndarray, k0: int, k1: int, carrot: np.ndarray, period: float,
                     fbl_every: int, gains: np.ndarray, fbl_out: np.ndarray, pid: np.ndarray,
                     pid_state: np.ndarray, dead_motor: int, state: np.ndarray, plant: np.ndarray,
                     systems: np.ndarray, spans: np.ndarray, work: np.ndarray,
                     plant_steps: int, depth: int, printed: int) -> tuple[int, int, float]:
    """Control steps ``k0 <= k < k1`` of :meth:`ClosedLoop.step` for the FBL law on the dynamic
    plant, compiled, each step's row (``COLUMNS``) into ``data[k]``: the carrot ``carrot[k]``
    (x, y, vx, vy, omega), :func:`fbl_kernel` every ``fbl_every`` steps (``gains``: its
    parameters, wheel radius and track; ``fbl_out`` holds its output between calls),
    :func:`pid_step` per wheel (``pid``: q0, q1, q2, limit; ``pid_state``: e1, e2, u right then
    left), the command held over ``plant_steps`` steps of :func:`plant_advance` (refined
    ``depth`` levels deep; ``dead_motor``: 0, or 1 / 2 for a right / left motor at 0 V;
    ``printed``: the law's AsPrinted flags). Returns (-1, _FINE, 0) or the step at which the run
    stopped being finite, why, and the offending value."""
    n = plant[P_GEAR]
    q0, q1, q2, limit = pid[0], pid[1], pid[2], pid[3]
    for k in range(k0, k1):
        t = k * period
        c_x, c_y, c_vx, c_vy, c_omega = (carrot[k, 0], carrot[k, 1], carrot[k, 2],
                                         carrot[k, 3], carrot[k, 4])
        x, y, theta = state[S_X], state[S_Y], state[S_THETA]
        omega_r, omega_l = state[S_W_R] / n, state[S_W_L] / n
        if k % fbl_every == 0:
            (fbl_out[0], fbl_out[1], fbl_out[2], fbl_out[3], singular, limited) = fbl_kernel(
                gains[0], gains[1], gains[2], gains[3], gains[4], gains[5], gains[6], gains[7],
                gains[8], gains[9], gains[10], gains[11], x, y, theta, c_x, c_y, c_vx, c_vy,
                c_omega, printed)
            fbl_out[4] = 1.0 if singular else 0.0
            fbl_out[5] = 1.0 if limited else 0.0
        ref_r, ref_l = fbl_out[0], fbl_out[1]
        error_r, error_l = ref_r - omega_r, ref_l - omega_l
        if not math.isfinite(error_r):
            return k, _PID_R, error_r
        u_r, pid_state[0], pid_state[1] = pid_step(q0, q1, q2, limit, pid_state[0],
                                                   pid_state[1], pid_state[2], error_r)
        pid_state[2] = u_r
        if not math.isfinite(error_l):
            return k, _PID_L, error_l
        u_l, pid_state[3], pid_state[4] = pid_step(q0, q1, q2, limit, pid_state[3],
                                                   pid_state[4], pid_state[5], error_l)
        pid_state[5] = u_l
        cmd_r = 0.0 if dead_motor == 1 else u_r
        cmd_l = 0.0 if dead_motor == 2 else u_l
        row = data[k]
        row[0], row[1], row[2], row[3] = t, x, y, theta
        row[4], row[5], row[6], row[7] = c_x, c_y, c_vx, c_vy
        row[8], row[9], row[10], row[11] = fbl_out[2], fbl_out[3], ref_r, ref_l
        row[12], row[13], row[14], row[15] = omega_r, omega_l, u_r, u_l
        row[16], row[17], row[18], row[19] = state[S_I_R], state[S_I_L], fbl_out[4], fbl_out[5]
        if not math.isfinite(cmd_r):
            return k, _COMMAND_R, cmd_r
        if not math.isfinite(cmd_l):
            return k, _COMMAND_L, cmd_l
        plant_advance(state, cmd_r, cmd_l, plant_steps, plant, systems, spans, work, depth)
        total = 0.0
        for j in range(len(row)):
            total += row[j]
        if not (math.isfinite(total) and state_finite(state)):
            return k, _NOT_FINITE, total
    return -1, _FINE, 0.0


def _run_compiled(loop: ClosedLoop, data: np.ndarray, every: int,
                  progress: Callable[[float], None] | None) -> None:
    """All rows of ``loop``'s run by :func:`fbl_dynamic_loop`, in chunks of ``every`` steps
    (``progress`` after each); the blocks' state is written back to ``loop`` at the end."""
    cfg = loop.config
    steps = len(data)
    period = cfg.pid.period
    times = np.arange(steps) * period
    carrot = carrots_at(loop.path, times, loop.lead_time, cfg.initial.ramp, loop.corners)
    f, c = cfg.fbl, cfg.robot.chassis
    gains = np.array([f.k_l, f.k_theta, f.rho, f.min_distance, f.min_cos,
                      f.curvature_compensation, f.chord_goal, f.goal_blend_speed,
                      f.wheel_speed_limit, f.catch_up_share, c.wheel_radius, c.track_width],
                     dtype=np.float64)
    right, left = loop.pid.right, loop.pid.left
    pid = np.array([right.q0, right.q1, right.q2, right.limit], dtype=np.float64)
    pid_state = np.array([right.e1, right.e2, right.u, left.e1, left.e2, left.u],
                         dtype=np.float64)
    fbl_out = np.zeros(6)
    plant = loop.plant
    plant_steps = round(period / plant.dt)
    dead_motor = {"": 0, "right": 1, "left": 2}[loop.faults.dead_motor]
    state = pack_state(plant.state)
    if progress is None:
        every = steps  # one call: nobody to tell in between
    for k0 in range(0, steps, every):
        k1 = min(k0 + every, steps)
        k, why, value = fbl_dynamic_loop(data, k0, k1, carrot, period, loop.fbl_every, gains,
                                         fbl_out, pid, pid_state, dead_motor, state,
                                         plant.params, plant.systems, plant.spans, plant._work,
                                         plant_steps, plant.refinement_depth,
                                         int(loop.as_printed & LAW_PRINTED))
        if k >= 0:
            raise _diverged(k * period, _WHY[why].format(value) if why in _WHY else "")
        if progress is not None and k1 % every == 0:
            progress(k1 / steps)
    plant.state = unpack_state(state)
    right.e1, right.e2, right.u, left.e1, left.e2, left.u = pid_state.tolist()
    loop.tick = steps
    loop.t = (steps - 1) * period
    loop.fbl_out = FblOutput(fbl_out[0], fbl_out[1], fbl_out[2], fbl_out[3], bool(fbl_out[4]),
                             bool(fbl_out[5]))


def run_open_loop(config: LoopConfig, u_r: float, u_l: float, duration: float, *,
                  as_printed: AsPrinted = AsPrinted.NONE) -> RunResult:
    """The dynamic plant alone under constant voltages (a step response); cost checked and
    state kept finite as in :func:`run_closed_loop` (``as_printed``: the plant's printed forms,
    ``wmr paper``'s demonstrations only)."""
    check_run_cost(dataclasses.replace(config, plant="dynamic"), duration)
    if not (math.isfinite(u_r) and math.isfinite(u_l)):
        raise ParameterError(f"open-loop voltages must be finite, got {u_r}, {u_l}")
    if as_printed & LAW_PRINTED:
        raise ParameterError(f"{as_printed!r}: an open-loop run has no law")
    plant = DynamicPlant(config.robot, config.sim.physics_dt, config.initial.resolve_origin(),
                         as_printed, config.surface)
    period = config.pid.period
    steps = int(round(duration / period)) + 1
    data = np.empty((steps, len(COLUMNS)))
    load_blocks()  # before the clock starts
    start = time.perf_counter()
    nan = math.nan
    for k in range(steps):
        s = plant.state
        if not _state_finite(plant):
            raise _diverged(k * period)
        w_r, w_l = plant.wheel_speeds
        data[k] = (k * period, s.pose.x, s.pose.y, s.pose.theta, nan, nan, nan, nan, nan, nan,
                   nan, nan, w_r, w_l, u_r, u_l, s.current_r, s.current_l, 0.0, 0.0)
        plant.advance(u_r, u_l, period)
    return RunResult(_columns(data), plant.energy, time.perf_counter() - start,
                     plant.state.slip_energy)


def plant_slips(config: LoopConfig, faults: Faults | None = None) -> bool:
    """Whether the run's plant has wheels that slip (``contact.model`` 1 on the dynamic plant,
    the plant's own keys of ``faults`` included)."""
    robot = config.robot.replace(faults.plant) if faults is not None and faults.plant else (
        config.robot)
    return config.plant == "dynamic" and robot.contact.slips


def reports_slip(config: LoopConfig, faults: Faults | None = None) -> bool:
    """Whether a run's metrics hold ``metrics.SLIP_METRICS``: its wheels slip, or its outer
    loop sees the wheel odometry (rigid runs on their own pose keep their metrics as they
    were)."""
    return plant_slips(config, faults) or config.feedback == "wheel_odom"


def run_metrics(series: Mapping[str, np.ndarray], config: LoopConfig,
                polyline: np.ndarray | None = None, *, settle: float = SETTLE_S,
                slip_energy_j: float | None = None) -> dict[str, float]:
    """``metrics.tracking_metrics`` with the run's own limits: the wheel-speed limit and the
    PID's voltage clamp (``pid.voltage_limit``, never above the supply); with
    ``slip_energy_j`` (``RunResult.slip_energy_j``, where :func:`reports_slip`) also that and
    the wheel odometry's drift (``metrics.odometry_metrics``, with the controllers' robot)."""
    metrics = tracking_metrics(series, config.robot, config.fbl.wheel_speed_limit, polyline,
                               voltage_limit=config.pid.output_limit(
                                   config.robot.motor.supply_voltage), settle=settle)
    if slip_energy_j is not None:
        metrics.update(slip_energy_j=float(slip_energy_j),
                       **odometry_metrics(series, config.robot))
    return metrics
