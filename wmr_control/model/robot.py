"""The robot's parameters, defined once with units, sources and bounds: the chassis (eq. 1-4),
the two DC motors (eq. 5-6, Fig. 2) and the wheels' contact with the floor (rigid, as the paper's,
or slipping: ``model.contact``), shared by the plant, the controllers and the nodes.

Every default describes one physically consistent vehicle close to the paper's (Nørgaard,
Poulsen, Ravn, DTU: about 80 kg, top speed about 0.8 m/s; see ``docs/errata.md``), driven by
two Maxon RE40 48 V motors (order no. 148867). A value of 0 for a friction, saturation or
dead-zone parameter switches that effect off.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from wmr_control.base.spec import (
    ParameterError,
    ParamGroup,
    Spec,
    non_negative,
    param,
    positive,
    short_repr,
)

# --------------------------------------------------------------------------------------------
# The vehicle
# --------------------------------------------------------------------------------------------

_DATASHEET = "Maxon RE40 48 V (148867) datasheet"


@dataclass(frozen=True)
class ChassisParams(ParamGroup):
    """Chassis geometry and mass properties (paper Section II, Fig. 1).

    The bounds hold any wheeled robot from a 0.1 kg desk toy to a 10 t vehicle; beyond them
    the model's numbers (and the simulation's conditioning) are not those of a robot.
    """

    prefix = "chassis"

    mass: float = positive(80.0, "kg", "chassis mass M (whole vehicle)",
                           "docs/errata.md: the DTU vehicle weighs about 80 kg",
                           minimum=0.1, maximum=1e4, bounds="a 0.1 kg toy to a 10 t vehicle")
    inertia: float = positive(4.9333, "kg*m^2", "yaw moment of inertia I about the centre of mass",
                              "uniform box l x b: M (l^2 + b^2) / 12",
                              minimum=1e-6, maximum=1e6,
                              bounds="M (l^2 + b^2) / 12 over the mass and size bounds")
    com_offset: float = param(0.15, "m",
                              "h: centre of mass ahead of the axle midpoint R (along X_R)",
                              "centre of mass at the chassis centre: h = d_f - l/2",
                              minimum=-10.0, maximum=10.0,
                              bounds="|h| below chassis.length (checked), at most 10 m")
    track_width: float = positive(0.5, "m", "b: distance between the wheels (eq. 2)",
                                  "design value for an 80 kg AGV", minimum=0.01, maximum=10.0,
                                  bounds="1 cm to 10 m: any wheeled robot")
    wheel_radius: float = positive(0.1, "m", "r: wheel radius (eq. 1-3)",
                                   "design value for an 80 kg AGV", minimum=1e-3, maximum=5.0,
                                   bounds="1 mm to 5 m: any wheel")
    length: float = positive(0.7, "m", "l: chassis length (Fig. 1)", "design value",
                             minimum=0.01, maximum=20.0, bounds="1 cm to 20 m: any robot")
    front_distance: float = non_negative(0.5, "m", "d_f: distance from the wheel axis to the front",
                                         "design value", maximum=20.0,
                                         bounds="within chassis.length (checked)")

    def check_consistency(self) -> None:
        if self.front_distance > self.length:
            raise ParameterError(
                f"chassis.front_distance ({self.front_distance:g} m) must not exceed "
                f"chassis.length ({self.length:g} m)")
        if abs(self.com_offset) >= self.length:
            raise ParameterError(
                f"chassis.com_offset: |h| = {abs(self.com_offset):g} m must be below "
                f"chassis.length ({self.length:g} m)")


@dataclass(frozen=True)
class MotorParams(ParamGroup):
    """One DC motor with its gear (the same on both sides; Fig. 2, eq. 5-6).

    The bounds hold any brushed DC drive from a 1 W micromotor to a 100 kW traction motor.
    The lower bounds of ``armature_inductance`` and the upper one of ``armature_resistance``
    keep the electrical time constant ``L_a / R_a >= 1 ns``: the plant's exact (matrix
    exponential) discretisation stays accurate to about 1e-7 at any step up to 1 s there.
    """

    prefix = "motor"

    gear_ratio: float = positive(
        90.0, "1", "N: motor turns per wheel turn (omega_m = N omega)",
        "sized to the top speed: no-load 48 V / K_e / N = 8.8 rad/s = 0.88 m/s at the wheel",
        minimum=0.1, maximum=1e4, bounds="an overdrive of 10:1 to a 10000:1 gear train")
    torque_constant: float = positive(0.0603, "N*m/A", "K_t = T_m / i_a", _DATASHEET,
                                      minimum=1e-4, maximum=100.0,
                                      bounds="micromotors (1 mN m/A) to traction motors")
    back_emf_constant: float = positive(0.0604386, "V*s/rad", "K_e = e / omega_m",
                                        _DATASHEET + ": speed constant 158 rpm/V",
                                        minimum=1e-4, maximum=100.0,
                                        bounds="as K_t, which it equals in SI units (checked "
                                        "within a factor 2)")
    armature_resistance: float = positive(1.16, "ohm", "R_a", _DATASHEET, minimum=1e-3,
                                          maximum=1e3, bounds="1 mohm to 1 kohm")
    armature_inductance: float = positive(0.33e-3, "H", "L_a", _DATASHEET, minimum=1e-6,
                                          maximum=10.0,
                                          bounds="1 uH (L_a / R_a >= 1 ns) to 10 H")
    rotor_inertia: float = positive(
        1.4635e-5, "kg*m^2", "J_r: rotor, gear and wheel inertia referred to the motor shaft",
        _DATASHEET + ": rotor 1.34e-5, plus a 2 kg wheel disc (0.01 kg m^2) / N^2",
        minimum=1e-9, maximum=10.0, bounds="a 6 mm micromotor to a large traction motor")
    viscous_friction: float = non_negative(
        1.0e-6, "N*m*s/rad", "b_m: viscous friction at the motor shaft",
        "assumed: 0.8 mN m of the no-load friction at 7580 rpm", maximum=10.0,
        bounds="at most 10 N m per rad/s")
    coulomb_friction: float = non_negative(
        3.37e-3, "N*m", "tau_c: Coulomb friction at the motor shaft",
        _DATASHEET + ": K_t * no-load current 69 mA - b_m * no-load speed", maximum=1e3,
        bounds="at most 1 kN m at the shaft")
    stiction_torque: float = non_negative(
        5.0e-3, "N*m",
        "T_s: breakaway torque; a shaft at rest stays at rest below it (Karnopp stick-slip)",
        "assumed 1.5 x tau_c (Armstrong-Helouvry et al. 1994, ref. [20])", maximum=1e3,
        bounds="0 or at least tau_c (checked), at most 1 kN m")
    current_limit: float = non_negative(
        6.0, "A", "armature current saturation |i| <= i_max (0: no limit)",
        "assumed drive peak limit, about 2 x the 3.12 A nominal current", maximum=1e4,
        bounds="0 (no limit) or enough torque to break away (checked), at most 10 kA")
    supply_voltage: float = positive(48.0, "V", "motor supply: commands are clamped to +-this",
                                     _DATASHEET + ": nominal voltage", minimum=0.1,
                                     maximum=1e4, bounds="0.1 V to 10 kV")
    dead_zone: float = non_negative(
        0.5, "V", "start dead zone of the drive: |u| below it gives 0 V at the armature",
        "assumed H-bridge dead band, about 1 % of the supply", maximum=1e4, max_exclusive=True,
        bounds="below the supply (checked)")

    def starting_current(self) -> tuple[float, bool]:
        """The largest armature current at rest [A]: the full supply above the dead zone over
        R_a (no back-EMF), or ``current_limit`` if lower (then True)."""
        stall = (self.supply_voltage - self.dead_zone) / self.armature_resistance
        if self.current_limit and self.current_limit < stall:
            return self.current_limit, True
        return stall, False

    def check_consistency(self) -> None:
        if self.dead_zone >= self.supply_voltage:
            raise ParameterError(
                f"motor.dead_zone ({self.dead_zone:g} V) must be below motor.supply_voltage "
                f"({self.supply_voltage:g} V)")
        if 0.0 < self.stiction_torque < self.coulomb_friction:
            raise ParameterError(
                f"motor.stiction_torque ({self.stiction_torque:g} N*m) must be 0 (off) or at least "
                f"motor.coulomb_friction ({self.coulomb_friction:g} N*m)")
        current, limited = self.starting_current()
        friction = max(self.stiction_torque, self.coulomb_friction)
        if self.torque_constant * current <= friction:
            raise ParameterError(
                f"the motor can never start: at rest it gives at most {self.torque_constant:g} "
                f"N*m/A x {current:g} A = {self.torque_constant * current:g} N*m (motor."
                f"{'current_limit' if limited else 'supply_voltage'}), not above the "
                f"{friction:g} N*m of its friction (motor.stiction_torque, "
                "motor.coulomb_friction)")
        ratio = self.torque_constant / self.back_emf_constant
        if not 0.5 <= ratio <= 2.0:
            raise ParameterError(
                f"motor.torque_constant ({self.torque_constant:g} N*m/A) and "
                f"motor.back_emf_constant ({self.back_emf_constant:g} V*s/rad) are one constant "
                f"in SI units: they may differ by a factor of 2 at most")


RIGID, SLIP = 0, 1  # contact.model


@dataclass(frozen=True)
class ContactParams(ParamGroup):
    """The wheels on the floor (``model.contact``): rigid (the paper's non-deforming wheels that
    never slip, the default) or slipping with Dugoff's friction curve.

    Two driven wheels and a free caster (no traction, no side force) ``caster_offset`` ahead of
    the axle share the weight statically: each wheel carries ``M g (1 - h / d_c) / 2``. The
    stiffnesses are per unit load (``C = k F_z``), so a heavier robot grips as much per kg.
    """

    prefix = "contact"

    model: float = param(RIGID, "1", "0: rigid (no slip, the paper's), 1: slip (Dugoff curve)",
                         "default: the paper's non-deforming wheels", minimum=0, maximum=1,
                         integer=True, bounds="the two models")
    friction: float = non_negative(
        0.8, "1", "mu: peak friction coefficient of a wheel on the floor (where no surface "
        "patch says otherwise)", "rubber on dry concrete, 0.8-0.9 in vehicle-dynamics texts "
        "(e.g. Wong, Theory of Ground Vehicles)", maximum=3.0,
        bounds="0 (ice-free glass) to 3 (racing slicks on glue)")
    longitudinal_stiffness: float = positive(
        30.0, "1", "C_x / F_z: traction force per unit slip ratio and unit normal load",
        "assumed: a solid rubber AGV wheel, stiffer per unit load than a pneumatic tyre (a "
        "softer one: docs/slip.md)",
        minimum=0.5, maximum=200.0, bounds="a soft foam wheel to a steel rail wheel")
    cornering_stiffness: float = positive(
        25.0, "1/rad", "C_alpha / F_z: side force per radian of slip angle and unit normal load",
        "assumed: a solid rubber AGV wheel, as longitudinal_stiffness",
        minimum=0.5, maximum=200.0, bounds="as longitudinal_stiffness")
    caster_offset: float = param(
        0.45, "m", "d_c: the free caster's contact ahead of the axle (negative: behind)",
        "near the front edge (chassis.front_distance 0.5 m)", minimum=-20.0, maximum=20.0,
        bounds="on the side of the centre of mass, beyond it (checked), within 20 m")
    slip_speed_floor: float = positive(
        0.1, "m/s", "v_0: slips are taken against max(|r omega|, |v_x|, v_0): the curve's "
        "low-speed regularisation", "assumed: a fifth of the paper's 0.5 m/s; a smaller one "
        "needs more sub-steps", minimum=0.01, maximum=1.0,
        bounds="1 cm/s to 1 m/s")

    @property
    def slips(self) -> bool:
        return self.model == SLIP


GRAVITY = 9.80665  # m/s^2, standard gravity


@dataclass(frozen=True)
class RobotParams:
    """The whole vehicle: chassis plus the two (identical) motors."""

    chassis: ChassisParams = field(default_factory=ChassisParams)
    motor: MotorParams = field(default_factory=MotorParams)
    contact: ContactParams = field(default_factory=ContactParams)

    GROUPS = ("chassis", "motor", "contact")

    def __post_init__(self) -> None:
        h, d = self.chassis.com_offset, self.contact.caster_offset
        if self.contact.slips and not (h == 0.0 or (h * d > 0.0 and abs(d) > abs(h))):
            raise ParameterError(
                f"contact.caster_offset ({d:g} m) must lie beyond the centre of mass "
                f"(chassis.com_offset {h:g} m), on its side of the axle: otherwise the robot "
                "tips over")

    @classmethod
    def specs(cls) -> dict[str, Spec]:
        return {**ChassisParams.specs(), **MotorParams.specs(), **ContactParams.specs()}

    def to_dict(self) -> dict[str, float]:
        return {**self.chassis.to_dict(), **self.motor.to_dict(), **self.contact.to_dict()}

    def replace(self, overrides: Mapping[str, Any]) -> RobotParams:
        """A validated copy with dotted-key overrides (``chassis.mass`` ...); none: this robot."""
        if not overrides:
            return self
        by_group: dict[str, dict[str, Any]] = {g: {} for g in self.GROUPS}
        for key, value in overrides.items():
            group = key.split(".", 1)[0]
            if group not in by_group:
                raise ParameterError(f"unknown parameter {short_repr(key)}")
            by_group[group][key] = value
        return RobotParams(self.chassis.replace(by_group["chassis"]),
                           self.motor.replace(by_group["motor"]),
                           self.contact.replace(by_group["contact"]))

    def wheel_load(self) -> float:
        """F_z: the static normal load on each driven wheel [N], the free caster carrying
        ``M g h / d_c`` (moments about the axle)."""
        c = self.chassis
        d = self.contact.caster_offset
        caster_share = c.com_offset / d if c.com_offset else 0.0
        return c.mass * GRAVITY * (1.0 - caster_share) / 2.0

    # Derived quantities shared by plant and controllers ------------------------------------

    @property
    def max_wheel_speed(self) -> float:
        """No-load wheel speed at full supply voltage [rad/s] (steady state, friction included)."""
        m = self.motor
        drive = m.torque_constant * (m.supply_voltage - m.dead_zone) / m.armature_resistance
        damping = (m.viscous_friction
                   + m.torque_constant * m.back_emf_constant / m.armature_resistance)
        return max(drive - m.coulomb_friction, 0.0) / damping / m.gear_ratio

    def wheel_modes(self) -> tuple[tuple[str, float, float], ...]:
        """The wheel-speed dynamics linearised (eq. 4-6 without inductance, Coulomb friction,
        stiction and limits) as two first-order modes, ``(name, a, b)`` of
        ``d omega / dt = -a omega + b u`` [1/s, rad/s^2 per V]: both wheels alike (straight
        motion: each drives half the mass) and opposite (turning about the axle: each drives
        the yaw inertia about the axle, ``I + m h^2``, times ``r^2 / (2 (b/2)^2)``), each plus the
        rotor referred to the wheel (``N^2 J_r``)."""
        c, m = self.chassis, self.motor
        rotor = m.gear_ratio**2 * m.rotor_inertia
        half_track = c.track_width / 2
        inertias = (("straight", c.mass * c.wheel_radius**2 / 2 + rotor),
                    ("turning", (c.inertia + c.mass * c.com_offset**2) * c.wheel_radius**2
                     / (2 * half_track**2) + rotor))
        damping = m.gear_ratio**2 * (m.torque_constant * m.back_emf_constant
                                     / m.armature_resistance + m.viscous_friction)
        drive = m.gear_ratio * m.torque_constant / m.armature_resistance
        return tuple((name, damping / j, drive / j) for name, j in inertias)

    def wheel_speed_gain(self) -> float:
        """Steady wheel speed per volt without Coulomb friction [rad/s/V] (ERRATA eq. 5-6 test)."""
        m = self.motor
        return m.torque_constant / (
            m.armature_resistance * m.viscous_friction + m.torque_constant * m.back_emf_constant
        ) / m.gear_ratio
