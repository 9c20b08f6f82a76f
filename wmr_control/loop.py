"""The closed loop of Fig. 4: carrot -> FBL (eq. 8-13) -> PID (eq. 15) -> plant (eq. 1-6).

:class:`ClosedLoop` owns one instance of each block and advances them by one inner-loop period.
The ROS nodes call the same blocks one each (``Path.sample``, ``fbl_law``,
``WheelSpeedPid.update``, ``DynamicPlant.advance``) with the same ordering: the controllers see
the state at ``t`` and their output is held over ``[t, t + T)``.

``wmr simulate`` (:func:`run_closed_loop`) runs the FBL law on the dynamic plant in the compiled
loop :func:`fbl_dynamic_loop`, which calls the blocks' own compiled functions (``fbl_kernel``,
``pid_step``, ``plant_advance``; the carrot, open loop, from ``carrots_at`` for all steps at
once); everything else (the other outer loops, the kinematic plant, sensor noise, lost
messages) loops over :meth:`ClosedLoop.step`, which calls the same functions one at a time.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .controllers import (
    CONTROLLERS,
    CarrotParams,
    KanayamaParams,
    PurePursuitParams,
    outer_law,
)
from .fbl import FblOutput, FblParams, fbl_kernel
from .jit import kernel
from .metrics import tracking_metrics
from .params import (
    ParameterError,
    ParamGroup,
    RobotParams,
    Spec,
    check_value,
    numeric_fields,
    param,
    positive,
    spec_of,
)
from .path_clock import (
    CornerParams,
    CornerSchedule,
    carrot_at,
    carrots_at,
    lead_param,
    ramp_param,
    time_ahead,
)
from .paths import MAX_EXTENT, PATHS, CarrotPoint, Path
from .pid import PidParams, WheelSpeedPid, pid_step
from .plant import (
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
from .routing import split_groups
from .sensors import NoiseParams, SensorNoise

#: One row per inner-loop step (wheel speeds at the wheel [rad/s], voltages [V], currents [A]).
COLUMNS = ("t", "x", "y", "theta", "x_ref", "y_ref", "vx_ref", "vy_ref", "e_l", "e_theta",
           "omega_r_ref", "omega_l_ref", "omega_r", "omega_l", "u_r", "u_l", "i_r", "i_l",
           "singular", "ref_limited")


@dataclass(frozen=True)
class SimParams(ParamGroup):
    """How the batch simulation integrates."""

    prefix = "sim"

    physics_dt: float = positive(0.005, "s", "plant integration step (divides pid.period)",
                                 "exact for the linear motor part; bench/simulate checks it",
                                 minimum=1e-5, maximum=1.0,
                                 bounds="10 us (sim_plant's physics_rate <= 100 kHz) to 1 s "
                                 "(at most pid.period, checked)")


@dataclass(frozen=True)
class InitialPose(ParamGroup):
    """Start pose; NaN fields mean "on the path's start, heading at the carrot" (see
    :meth:`resolve`). ``lead`` and ``ramp``: how the carrot starts, as the carrot node's
    (``path_clock.CarrotStart``)."""

    prefix = "initial"

    x: float = param(math.nan, "m", "initial x", "default: the path's start",
                     minimum=-MAX_EXTENT, maximum=MAX_EXTENT, bounds="within 1000 km")
    y: float = param(math.nan, "m", "initial y", "default: the path's start",
                     minimum=-MAX_EXTENT, maximum=MAX_EXTENT, bounds="within 1000 km")
    theta: float = param(math.nan, "rad", "initial heading", "default: at the carrot's start "
                         "(the path's tangent where it starts straight)",
                         minimum=-2 * math.pi, maximum=2 * math.pi,
                         bounds="one turn either way")
    lead: float = lead_param()
    ramp: float = ramp_param()

    def __post_init__(self) -> None:
        for f in numeric_fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and math.isnan(value):
                continue  # unset: the path's start
            object.__setattr__(self, f.name, check_value(self.key(f.name), value, spec_of(f)))

    def resolve_origin(self) -> Pose:
        """The pose with unset fields at 0 (for runs without a path)."""
        return Pose(*(0.0 if math.isnan(v) else v for v in (self.x, self.y, self.theta)))

    def resolve(self, path: Path) -> Pose:
        """Unset fields from the path: its start, heading at the carrot's start point ``lead``
        ahead (the tangent on a straight start; on a curve of curvature kappa the chord,
        asin(lead kappa / 2) off the tangent), so ``e_theta(0) = 0`` as well as ``e_l(0) = 0``."""
        start = path.sample(0.0)
        if math.isnan(self.theta):
            ahead = path.sample(time_ahead(path, 0.0, self.lead, path.duration))
            dx, dy = ahead.x - start.x, ahead.y - start.y
            theta = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-9 else start.heading
        else:
            theta = self.theta
        return Pose(start.x if math.isnan(self.x) else self.x,
                    start.y if math.isnan(self.y) else self.y, theta)


@dataclass(frozen=True)
class LoopConfig:
    """Everything a closed-loop run needs besides the path."""

    robot: RobotParams = field(default_factory=RobotParams)
    fbl: FblParams = field(default_factory=FblParams)
    pid: PidParams = field(default_factory=PidParams)
    sim: SimParams = field(default_factory=SimParams)
    initial: InitialPose = field(default_factory=InitialPose)
    plant: str = "dynamic"
    controller: str = "fbl"
    carrot: CarrotParams = field(default_factory=CarrotParams)
    pure_pursuit: PurePursuitParams = field(default_factory=PurePursuitParams)
    kanayama: KanayamaParams = field(default_factory=KanayamaParams)
    corner: CornerParams = field(default_factory=CornerParams)

    def __post_init__(self) -> None:
        if self.plant not in ("dynamic", "kinematic"):
            raise ParameterError(f"plant must be 'dynamic' or 'kinematic', got {self.plant!r}")
        if self.controller not in CONTROLLERS:
            raise ParameterError(f"controller must be one of {', '.join(CONTROLLERS)}, "
                                 f"got {self.controller!r}")
        ratio(self.fbl.period, self.pid.period, "1 / fbl.rate", "pid.period")
        ratio(self.pid.period, self.sim.physics_dt, "pid.period", "sim.physics_dt")
        self.pid.check_against(self.robot.motor)


def ratio(long: float, short: float, long_name: str, short_name: str) -> int:
    """``long / short`` as a whole number, or a ParameterError."""
    n = round(long / short)
    if n < 1 or abs(n * short - long) > 1e-9 * long:
        raise ParameterError(f"{long_name} ({long:g} s) must be a whole multiple of "
                             f"{short_name} ({short:g} s)")
    return n


def outer_loop(config: LoopConfig, pose: Pose, carrot: CarrotPoint) -> FblOutput:
    """The selected outer loop (``config.controller``) at one sample."""
    c = config.robot.chassis
    return outer_law(config.controller, config, c.wheel_radius, c.track_width, pose, carrot)


def make_plant(config: LoopConfig, pose: Pose) -> DynamicPlant | KinematicPlant:
    cls = DynamicPlant if config.plant == "dynamic" else KinematicPlant
    return cls(config.robot, config.sim.physics_dt, pose)


@dataclass(frozen=True)
class Faults:
    """Disturbances of a fault run (``bench/faults.py``); the default is a healthy robot.

    ``plant`` overrides robot keys of the plant only (``{"chassis.mass": 120}``): the
    controllers keep the nominal model. ``drop_share`` of the feedback samples and, separately,
    of the commands are lost (the receiver keeps the previous one). ``dead_motor`` ("right" or
    "left") gets 0 V whatever is commanded.
    """

    dead_motor: str = ""
    drop_share: float = 0.0
    noise: NoiseParams = field(default_factory=NoiseParams)
    plant: Mapping[str, float] = field(default_factory=dict)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.dead_motor not in ("", "right", "left"):
            raise ParameterError(f"dead_motor must be '', 'right' or 'left', got "
                                 f"{self.dead_motor!r}")
        if not 0.0 <= self.drop_share < 1.0:
            raise ParameterError(f"drop_share must be in [0, 1), got {self.drop_share}")


class ClosedLoop:
    """One robot, its two controllers and its carrot, advanced one inner period at a time."""

    def __init__(self, path: Path, config: LoopConfig, faults: Faults | None = None) -> None:
        self.path = path
        self.config = config
        self.faults = faults or Faults()
        robot = config.robot
        plant_config = config
        if self.faults.plant:
            plant_config = dataclasses.replace(config, robot=robot.replace(self.faults.plant))
        self._plant_config = plant_config
        self.plant = make_plant(plant_config, config.initial.resolve(path))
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
        self._command = (0.0, 0.0)  # what the plant applies (kept when a command is lost)
        #: disturbances (``disturbances.py``): the supply sagging to this voltage, a wheel
        #: ("right" / "left") held still by hand
        self.supply_cap = math.inf
        self.held_wheel = ""
        noise = self.faults.noise
        #: whether :func:`run_closed_loop` runs this loop compiled (:func:`fbl_dynamic_loop`):
        #: the FBL law on the dynamic plant without sensor noise or lost messages
        self.compiled = (config.controller == "fbl" and isinstance(self.plant, DynamicPlant)
                         and not self.faults.drop_share and not (
                             noise.position_std or noise.heading_std or noise.wheel_speed_std))

    def _measure(self) -> tuple[Pose, float, float]:
        """What the controllers see: the state with sensor noise, or the last sample if lost."""
        f = self.faults
        if self._seen is not None and f.drop_share and self._rng.random() < f.drop_share:
            return self._seen
        p = self.plant.state.pose
        w_r, w_l = self.plant.wheel_speeds
        if f.noise.position_std or f.noise.heading_std or f.noise.wheel_speed_std:
            p = Pose(*self._noise.pose(p.x, p.y, p.theta))
            w_r, w_l = self._noise.wheel_speeds(self.plant.wheel_speeds)
        self._seen = (p, w_r, w_l)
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
            self.fbl_out = outer_loop(cfg, seen_pose, carrot)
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
        ``initialpose`` and ``~/reset``): the controllers carry on."""
        self.plant = make_plant(self._plant_config, pose)


MAX_SAMPLES = 1_000_000  # control steps a run keeps (in memory: 160 MB of rows, plus one)
MAX_PLANT_STEPS = 10_000_000  # plant steps a run may take: about a minute of computing (up to
# about 30 times more where motors keep changing mode: those steps are refined, see plant.py)


class SimulationError(ValueError):
    """A run whose state stopped being finite: an error, never a result."""


MIN_RUN_STEPS = 1  # control steps: fewer give one sample, and no metric is defined on it


def check_run_cost(config: LoopConfig, duration: float, name: str = "--duration") -> None:
    """Refuse up front a run whose cost is unbounded or too large, or that is too short for any
    metric: ``duration`` must be finite and positive, at least ``MIN_RUN_STEPS`` control
    steps, its control steps fit in ``MAX_SAMPLES`` (every step is kept) and its plant
    steps in ``MAX_PLANT_STEPS`` (bounded computing time). One line says which and why."""
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ParameterError(f"{name} must be a finite, positive number of seconds, got "
                             f"{duration}")
    period = config.pid.period
    samples = duration / period
    if samples < MIN_RUN_STEPS:
        raise ParameterError(
            f"{name} {duration:g} s is shorter than {MIN_RUN_STEPS} control step of pid.period "
            f"{period:g} s: a run needs two samples for any metric (the path as a line, not a "
            "point)")
    if samples > MAX_SAMPLES:
        raise ParameterError(
            f"{name} {duration:g} s is {samples:.3g} control steps at pid.period {period:g} s; a "
            f"run keeps every step in memory and may have at most {MAX_SAMPLES:g} "
            f"({MAX_SAMPLES * period:g} s at this period)")
    if config.plant == "dynamic":
        dt = config.sim.physics_dt
        steps = duration / dt
        if steps > MAX_PLANT_STEPS:
            raise ParameterError(
                f"{name} {duration:g} s is {steps:.3g} plant steps at sim.physics_dt {dt:g} s; a "
                f"run may take at most {MAX_PLANT_STEPS:g} (about a minute of computing): "
                f"shorten it or use a larger sim.physics_dt")


def _diverged(t: float, why: str = "") -> SimulationError:
    return SimulationError(
        f"the simulation stopped being finite at t = {t:.6g} s{f' ({why})' if why else ''}: no "
        "result; the parameters are beyond what the model can integrate")


def _state_finite(plant: DynamicPlant | KinematicPlant) -> bool:
    return state_finite(pack_state(plant.state))


@dataclass
class RunResult:
    """A finished run: the time series (``COLUMNS``) and the plant's own energy count."""

    series: dict[str, np.ndarray]
    energy_j: float
    wall_time: float


def run_closed_loop(path: Path, config: LoopConfig, duration: float,
                    progress: Callable[[float], None] | None = None,
                    faults: Faults | None = None) -> RunResult:
    """Simulate ``duration`` seconds; ``progress(fraction)`` is called about every 10 %.

    The cost is checked first (:func:`check_run_cost`); a state that stops being finite raises
    :class:`SimulationError` (never a result with NaN in it)."""
    check_run_cost(config, duration)
    loop = ClosedLoop(path, config, faults)
    steps = int(round(duration / config.pid.period)) + 1
    data = np.empty((steps, len(COLUMNS)))
    start = time.perf_counter()
    every = max(steps // 10, 1)
    if loop.compiled:
        _run_compiled(loop, data, every, progress)
        wall = time.perf_counter() - start
        return RunResult({c: data[:, j] for j, c in enumerate(COLUMNS)}, loop.plant.energy, wall)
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
    return RunResult({c: data[:, j] for j, c in enumerate(COLUMNS)}, loop.plant.energy, wall)


# Why the compiled loop stopped (its second return value).
_FINE, _PID_R, _PID_L, _COMMAND_R, _COMMAND_L, _NOT_FINITE = range(6)
_WHY = {_PID_R: "PID error must be finite, got {}", _PID_L: "PID error must be finite, got {}",
        _COMMAND_R: "u_r must be finite, got {}", _COMMAND_L: "u_l must be finite, got {}"}


@kernel
def fbl_dynamic_loop(data: np.ndarray, k0: int, k1: int, carrot: np.ndarray, period: float,
                     fbl_every: int, gains: np.ndarray, fbl_out: np.ndarray, pid: np.ndarray,
                     pid_state: np.ndarray, dead_motor: int, state: np.ndarray, plant: np.ndarray,
                     systems: np.ndarray, spans: np.ndarray, work: np.ndarray,
                     plant_steps: int, depth: int) -> tuple[int, int, float]:
    """Control steps ``k0 <= k < k1`` of :meth:`ClosedLoop.step` for the FBL law on the dynamic
    plant, compiled, each step's row (``COLUMNS``) into ``data[k]``: the carrot ``carrot[k]``
    (x, y, vx, vy, omega), :func:`fbl_kernel` every ``fbl_every`` steps (``gains``: its
    parameters, wheel radius and track; ``fbl_out`` holds its output between calls),
    :func:`pid_step` per wheel (``pid``: q0, q1, q2, limit; ``pid_state``: e1, e2, u right then
    left), the command held over ``plant_steps`` steps of :func:`plant_advance` (refined
    ``depth`` levels deep; ``dead_motor``:
    0, or 1 / 2 for a right / left motor at 0 V). Returns (-1, _FINE, 0) or the step at which
    the run stopped being finite, why, and the offending value."""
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
                c_omega)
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
    for k0 in range(0, steps, every):
        k1 = min(k0 + every, steps)
        k, why, value = fbl_dynamic_loop(data, k0, k1, carrot, period, loop.fbl_every, gains,
                                         fbl_out, pid, pid_state, dead_motor, state,
                                         plant.params, plant.systems, plant.spans, plant._work,
                                         plant_steps, plant.refinement_depth)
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


def run_open_loop(config: LoopConfig, u_r: float, u_l: float, duration: float) -> RunResult:
    """The dynamic plant alone under constant voltages (a step response); cost checked and
    state kept finite as in :func:`run_closed_loop`."""
    check_run_cost(dataclasses.replace(config, plant="dynamic"), duration)
    if not (math.isfinite(u_r) and math.isfinite(u_l)):
        raise ParameterError(f"open-loop voltages must be finite, got {u_r}, {u_l}")
    plant = DynamicPlant(config.robot, config.sim.physics_dt, config.initial.resolve_origin())
    period = config.pid.period
    steps = int(round(duration / period)) + 1
    data = np.empty((steps, len(COLUMNS)))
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
    return RunResult({c: data[:, j] for j, c in enumerate(COLUMNS)}, plant.energy,
                     time.perf_counter() - start)


def run_metrics(series: Mapping[str, np.ndarray], config: LoopConfig,
                polyline: np.ndarray | None = None) -> dict[str, float]:
    """``metrics.tracking_metrics`` with the run's own limits: the wheel-speed limit and the
    PID's voltage clamp (``pid.voltage_limit``, never above the supply)."""
    return tracking_metrics(series, config.robot, config.fbl.wheel_speed_limit, polyline,
                            voltage_limit=config.pid.output_limit(
                                config.robot.motor.supply_voltage))


def print_progress(fraction: float) -> None:
    print(f"  {fraction * 100:5.1f} %", file=sys.stderr, flush=True)


CONTROLLER_GROUPS: dict[str, type[ParamGroup]] = {
    "fbl": FblParams, "pid": PidParams, "sim": SimParams, "initial": InitialPose,
    "carrot": CarrotParams, "pure_pursuit": PurePursuitParams, "kanayama": KanayamaParams,
    "corner": CornerParams}


def loop_config(values: Mapping[str, Any], plant: str = "dynamic",
                robot: RobotParams | None = None, controller: str = "fbl") -> LoopConfig:
    """A validated :class:`LoopConfig` from dotted keys (robot, ``fbl.``, ``pid.``, ``sim.``,
    ``initial.``); path keys (``lemniscate.size``) are left to :func:`paths.make_path`."""
    groups = split_groups(values, (*RobotParams.GROUPS, *CONTROLLER_GROUPS), ignored=PATHS)
    robot_values = {k: v for g in RobotParams.GROUPS for k, v in groups[g].items()}
    return LoopConfig(
        robot=(robot or RobotParams()).replace(robot_values),
        **{g: cls().replace(groups[g]) for g, cls in CONTROLLER_GROUPS.items()},
        plant=plant, controller=controller,
    )


def all_specs() -> dict[str, Spec]:
    """Every simulation key with its spec (robot and controllers)."""
    specs = RobotParams.specs()
    for cls in CONTROLLER_GROUPS.values():
        specs.update(cls.specs())
    return specs
