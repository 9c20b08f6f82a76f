"""Which node (or parameter group) owns a dotted key: the one place prefixes are routed.

``wmr simulate`` splits its keys into parameter groups (:func:`split_groups`); ``wmr bringup``
gives each node the keys it declares, and ``replay --check-fbl`` the checking controller its
own (:func:`route_keys` over a table of :class:`Route`). A key belongs to a prefix when it
starts with ``prefix + "."``; a node either keeps the whole key (``chassis.mass``), drops the
prefix (``fbl.rho`` -> ``rho``: the node's own parameters), or takes single keys by name.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from wmr_control.control.outer_laws import CONTROLLERS
from wmr_control.paths.reference import PATHS


@dataclass(frozen=True)
class Route:
    """The keys one node takes, and the name it declares each under."""

    kept: tuple[str, ...] = ()  # prefixes whose keys the node declares as they are
    stripped: tuple[str, ...] = ()  # prefixes the node's own names go without
    exact: Mapping[str, str] = field(default_factory=dict)  # single keys -> the node's name

    def name_for(self, key: str) -> str | None:
        """The node's parameter name for ``key``, or None if the node does not take it."""
        if key in self.exact:
            return self.exact[key]
        for prefix in self.stripped:
            if key.startswith(prefix + "."):
                return key[len(prefix) + 1:]
        if any(key.startswith(prefix + ".") for prefix in self.kept):
            return key
        return None

    def patterns(self) -> list[str]:
        return [*(p + ".*" for p in (*self.kept, *self.stripped)), *self.exact]


def route_keys(values: Mapping[str, Any], routes: Mapping[str, Route],
               unknown: Callable[[str], Exception] | None = None
               ) -> dict[str, dict[str, Any]]:
    """Per node, the keys its route takes under the node's names. A key no route takes is
    raised as ``unknown(key)`` if given, else left to the caller (``wmr simulate`` keys
    such as ``sim.*`` no node declares)."""
    out: dict[str, dict[str, Any]] = {node: {} for node in routes}
    for key, value in values.items():
        taken = False
        for node, route in routes.items():
            name = route.name_for(key)
            if name is not None:
                out[node][name] = value
                taken = True
        if not taken and unknown is not None:
            raise unknown(key)
    return out


def known_patterns(routes: Mapping[str, Route]) -> list[str]:
    """Every key pattern some route takes, once each, in table order."""
    return list(dict.fromkeys(p for route in routes.values() for p in route.patterns()))


ROBOT = ("chassis", "motor")  # the controllers' model of the robot (sim_plant: and "contact")

#: The tracking graph (``wmr bringup``): each node's keys among ``wmr simulate``'s.
GRAPH_ROUTES: dict[str, Route] = {
    "sim_plant": Route(kept=(*ROBOT, "contact")),
    "carrot": Route(kept=(*PATHS, "corner"),
                    exact={"initial.lead": "lead", "initial.ramp": "ramp"}),
    "fbl_controller": Route(kept=(*ROBOT, *(c for c in CONTROLLERS if c != "fbl")),
                            stripped=("fbl",)),
    "pid_controller": Route(kept=ROBOT, stripped=("pid",)),
}

#: The simulated base (``wmr bringup --base``): every ``--set`` key has an owner here.
BASE_ROUTES: dict[str, Route] = {
    "sim_plant": Route(kept=(*ROBOT, "contact", "initial", "noise", "slip"),
                       exact={"surface": "surface"}),
    "pid_controller": Route(kept=ROBOT, stripped=("pid",)),
    "diff_drive": Route(kept=("chassis", "linear.x", "angular.z", "odom"),
                        exact={k: k for k in ("cmd_vel_timeout", "wheel_speed_limit",
                                              "use_stamped_cmd_vel")}),
}
