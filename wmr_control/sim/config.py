"""The configuration of a batch run: the simulation's own keys (``sim.*``), the start pose, the
controllers' groups, faults, and every key of ``wmr simulate`` validated into one
:class:`LoopConfig` (:func:`loop_config`); what a run may cost (:func:`check_run_cost`)."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

from wmr_control.base.spec import (
    ParameterError,
    ParamGroup,
    Spec,
    check_value,
    numeric_fields,
    param,
    positive,
    ratio,
    spec_of,
    split_groups,
)
from wmr_control.control.fbl import FblParams
from wmr_control.control.outer_laws import (
    CONTROLLERS,
    CarrotParams,
    KanayamaParams,
    PurePursuitParams,
)
from wmr_control.control.pid import PidParams
from wmr_control.model.contact import Patch
from wmr_control.model.plant import (
    Pose,
    slip_substeps,
)
from wmr_control.model.robot import RobotParams
from wmr_control.model.sensors import NoiseParams
from wmr_control.paths.clock import (
    CornerParams,
    lead_param,
    ramp_param,
    time_ahead,
)
from wmr_control.paths.reference import MAX_EXTENT, PATHS, Path
from wmr_control.sim import FEEDBACKS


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
    (``paths.clock.CarrotStart``)."""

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
    #: the floor's friction patches (``model.contact``; only wheels that slip feel them)
    surface: tuple[Patch, ...] = ()
    #: what the outer loop sees (``sim.FEEDBACKS``): the plant's pose, or ``wheel_odom``, the
    #: dead reckoning of its wheel angles (the recorded x, y, theta stay the plant's)
    feedback: str = "truth"

    def __post_init__(self) -> None:
        if self.plant not in ("dynamic", "kinematic"):
            raise ParameterError(f"plant must be 'dynamic' or 'kinematic', got {self.plant!r}")
        if self.plant == "kinematic" and self.robot.contact.slips:
            raise ParameterError("contact.model 1 (wheels that slip) needs the dynamic plant: "
                                 "the kinematic plant's wheels turn exactly at their references "
                                 "and never slip")
        if self.feedback not in FEEDBACKS:
            raise ParameterError(f"feedback must be one of {', '.join(FEEDBACKS)}, got "
                                 f"{self.feedback!r}")
        if self.controller not in CONTROLLERS:
            raise ParameterError(f"controller must be one of {', '.join(CONTROLLERS)}, "
                                 f"got {self.controller!r}")
        ratio(self.fbl.period, self.pid.period, "1 / fbl.rate", "pid.period")
        ratio(self.pid.period, self.sim.physics_dt, "pid.period", "sim.physics_dt")
        self.pid.check_against(self.robot)
        if self.plant == "dynamic" and self.robot.contact.slips:
            slip_substeps(self.robot, self.sim.physics_dt)  # a motor too fast for the step


MAX_LATENCY = 1000  # inner periods of feedback delay a fault run may have (5 s at 5 ms)


@dataclass(frozen=True)
class Faults:
    """Disturbances of a fault run (``bench/faults.py``); the default is a healthy robot.

    ``plant`` overrides robot keys of the plant only (``{"chassis.mass": 120}``): the
    controllers keep the nominal model. ``drop_share`` of the feedback samples and, separately,
    of the commands are lost (the receiver keeps the previous one). ``dead_motor`` ("right" or
    "left") gets 0 V whatever is commanded. ``latency`` inner periods: the controllers see each
    feedback sample that many periods late (the transport and scheduling delay of a real-time
    graph; 0 is the paper's loop, which answers each sample within its period).
    """

    dead_motor: str = ""
    drop_share: float = 0.0
    latency: int = 0
    noise: NoiseParams = field(default_factory=NoiseParams)
    plant: Mapping[str, float] = field(default_factory=dict)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.dead_motor not in ("", "right", "left"):
            raise ParameterError(f"dead_motor must be '', 'right' or 'left', got "
                                 f"{self.dead_motor!r}")
        if not 0.0 <= self.drop_share < 1.0:
            raise ParameterError(f"drop_share must be in [0, 1), got {self.drop_share}")
        if not (isinstance(self.latency, int) and 0 <= self.latency <= MAX_LATENCY):
            raise ParameterError(f"latency must be a whole number of periods from 0 to "
                                 f"{MAX_LATENCY}, got {self.latency!r}")


MAX_SAMPLES = 1_000_000  # control steps a run keeps (in memory: 160 MB of rows, plus one)
MAX_PLANT_STEPS = 10_000_000  # plant steps a run may take: about a minute of computing (up to
# about 30 times more where motors keep changing mode: those steps are refined, see plant.py)


class SimulationError(ValueError):
    """A run whose state stopped being finite: an error, never a result (``time``: when, in
    simulated seconds, NaN where unknown)."""

    time: float = math.nan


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
        per_step = slip_substeps(config.robot, dt) if config.robot.contact.slips else 1
        if steps * per_step > MAX_PLANT_STEPS:
            raise ParameterError(
                f"{name} {duration:g} s is {steps * per_step:.3g} sub-steps of the slipping "
                f"plant ({per_step} per step of {dt:g} s); a run may take at most "
                f"{MAX_PLANT_STEPS:g}: shorten it")


CONTROLLER_GROUPS: dict[str, type[ParamGroup]] = {
    "fbl": FblParams, "pid": PidParams, "sim": SimParams, "initial": InitialPose,
    "carrot": CarrotParams, "pure_pursuit": PurePursuitParams, "kanayama": KanayamaParams,
    "corner": CornerParams}


def loop_config(values: Mapping[str, Any], plant: str = "dynamic",
                robot: RobotParams | None = None, controller: str = "fbl",
                surface: tuple[Patch, ...] = (), feedback: str = "truth") -> LoopConfig:
    """A validated :class:`LoopConfig` from dotted keys (robot, ``fbl.``, ``pid.``, ``sim.``,
    ``initial.``); path keys (``lemniscate.size``) are left to ``paths.reference.make_path``;
    ``surface``: the floor's friction patches; ``feedback``: what the outer loop sees."""
    groups = split_groups(values, (*RobotParams.GROUPS, *CONTROLLER_GROUPS), ignored=PATHS)
    robot_values = {k: v for g in RobotParams.GROUPS for k, v in groups[g].items()}
    return LoopConfig(
        robot=(robot or _default(RobotParams)).replace(robot_values),
        **{g: _default(cls).replace(groups[g]) for g, cls in CONTROLLER_GROUPS.items()},
        plant=plant, controller=controller, surface=tuple(surface), feedback=feedback,
    )


G = TypeVar("G")


@functools.cache
def _default(cls: type[G]) -> G:
    """The group (or robot) of defaults, validated once: they are frozen (a sweep validated
    every group's defaults again for each of its runs)."""
    return cls()


def all_specs() -> dict[str, Spec]:
    """Every simulation key with its spec (robot and controllers)."""
    specs = RobotParams.specs()
    for cls in CONTROLLER_GROUPS.values():
        specs.update(cls.specs())
    return specs
