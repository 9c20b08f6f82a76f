"""What launch/wmr_sim.launch.py starts: its launch arguments, and for each node the parameter
sources it gets, in order. Pure (no launch, launch_ros or rclpy import), so the ordering is
testable without ROS; the launch file only turns this plan into ``Node`` actions.

Parameter sources of a node, lowest priority first:

1. ``config/robot.yaml`` (``/**``: the robot, read by every node);
2. ``config/wmr_control.yaml`` (each node's defaults);
3. ``params_file``, if given (the user's file);
4. the launch arguments, last: ``lockstep`` for the nodes of the loop (``markers`` only
   watches), ``use_sim_time: true`` for the nodes that follow sim_plant's clock in lockstep
   (sim_plant owns the clock and never takes it), ``trajectory`` for carrot when given, and
   sim_plant's start on the path (``initial.x``, ``initial.y``, ``initial.theta``: the path's
   start heading at the carrot ``lead`` ahead, as ``wmr simulate`` and ``wmr bringup`` start;
   the lemniscate starts at 45 deg) unless ``params_file`` places the robot (``initial.*``).

``feedback:=wheel_odom`` closes the loop on the robot's wheel odometry alone: sim_plant publishes
``wheel_odom`` (``publish_wheel_odom``) and carrot's and fbl_controller's ``odom`` input is
remapped to it, while ``odom`` (the truth) still reaches markers and a recorder.

``base:=true`` starts the simulated differential-drive base instead of the tracking graph:
``sim_plant``, ``pid_controller`` and ``diff_drive`` (cmd_vel in), plus ``markers``.
``loopback:=true`` (with ``base:=true``) gives Nav2's controller server what
``nav2_loopback_sim`` gives it: sim_plant owns ``/clock`` (every node on simulated time) and
broadcasts ``map -> odom`` (``map_frame``; an ``initialpose`` in ``map`` moves it), and
diff_drive takes plain ``Twist`` (Nav2 Jazzy's default) unless ``stamped_cmd_vel:=true``.
``foxglove:=true`` adds ``foxglove_bridge`` (the graph live in Foxglove, from the venv) on
``foxglove_port`` and ``foxglove_address`` when given (else the files': 8765, this machine
only). ``lifecycle:=true`` starts the control nodes' managed variants (``<name>_managed``:
``nodes.lifecycle``), each given ``autostart`` (default true: it configures and activates
itself, as Nav2's lifecycle manager brings its servers up; false: ``ros2 lifecycle set``).

launch_ros writes (4) as a params file keyed by the node's full name (``/<ns>/<node>``) and
passes it last. rcl applies the entries of all files in the order in which a node key first
appeared, later values of a key replacing earlier ones; so (4) wins over every entry of (1)-(3)
keyed ``/**``, ``<node>`` or the full name (the forms ``ros2 param dump`` and these files use).

``lockstep`` always comes from its launch argument (default false), whatever the files say: all
four nodes and ``use_sim_time`` must agree on it. ``trajectory`` given overrides the files; left
empty, the files decide (wmr_control.yaml: lemniscate).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from wmr_control.base.names import namespace_problem
from wmr_control.base.spec import ParameterError
from wmr_control.paths.reference import PATHS, make_path
from wmr_control.sim import FEEDBACKS
from wmr_control.storage.live_view import bind_address, port_number

CONTROL_NODES = ("sim_plant", "carrot", "fbl_controller", "pid_controller", "diff_drive")
NODES = ("sim_plant", "carrot", "fbl_controller", "pid_controller",
         "markers")  # the tracking graph; markers: RViz's view of the run, outside the loop
BASE_NODES = ("sim_plant", "pid_controller", "diff_drive", "markers")  # base:=true
VIEW_NODE = "foxglove_bridge"  # foxglove:=true: the live view, outside the loop
CLOCK_OWNER = "sim_plant"
FEEDBACK_NODES = ("carrot", "fbl_controller")  # the nodes that take the robot's pose on odom


@dataclass(frozen=True)
class Argument:
    """A launch argument of wmr_sim.launch.py."""

    name: str
    default: str
    description: str


ARGUMENTS = (
    Argument("trajectory", "", f"{', '.join(PATHS)}; empty: from the parameter files "
             "(wmr_control.yaml: lemniscate). Overrides params_file"),
    Argument("lockstep", "false", "true: simulated time, one step per controller answer (every "
             "node; overrides params_file)"),
    Argument("namespace", "", "namespace of the robot"),
    Argument("params_file", "", "a ROS params file applied after the package's defaults and "
             "before the launch arguments"),
    Argument("lifecycle", "false", "true: the control nodes as managed (lifecycle) nodes "
             "(<name>_managed executables), unconfigured until told or autostart:=true"),
    Argument("autostart", "true", "with lifecycle:=true: each managed node configures and "
             "activates itself at start (Nav2's lifecycle manager's autostart)"),
    Argument("feedback", "truth", "the robot's pose the controllers follow: truth (sim_plant's "
             "odom) or wheel_odom (dead-reckoned from the wheel angles: the loop closed on "
             "odometry alone; the truth still on odom)"),
    Argument("base", "false", "true: the simulated diff-drive base (sim_plant, pid_controller, "
             "diff_drive: drive it on cmd_vel) instead of carrot and fbl_controller"),
    Argument("loopback", "false", "with base:=true: what Nav2's controller server needs of "
             "a simulator (nav2_loopback_sim's interface): sim_plant owns /clock (every node "
             "on simulated time) and broadcasts map -> odom"),
    Argument("stamped_cmd_vel", "", "with base:=true: true or false sets diff_drive's "
             "use_stamped_cmd_vel; empty: the files decide (TwistStamped), and with "
             "loopback:=true false (Nav2 Jazzy's default, Twist)"),
    Argument("foxglove", "false", "true: also foxglove_bridge, the graph live in Foxglove "
             "(ws://<foxglove_address>:<foxglove_port>)"),
    Argument("foxglove_port", "", "the Foxglove WebSocket server's TCP port (with "
             "foxglove:=true; 0: any free port, logged); empty: from the parameter files "
             "(wmr_control.yaml: 8765)"),
    Argument("foxglove_address", "", "the address it listens on: 127.0.0.1 this machine "
             "only, 0.0.0.0 every interface; empty: from the parameter files "
             "(wmr_control.yaml: 127.0.0.1)"),
)


class LaunchArgumentError(ValueError):
    """A launch argument's value is refused (the message names it)."""


@dataclass(frozen=True)
class NodePlan:
    """One node to start: executable and node name, namespace, ordered parameter sources
    (file paths and one dict of explicit overrides, last)."""

    name: str
    namespace: str
    parameters: list[str | dict[str, Any]]
    remappings: tuple[tuple[str, str], ...] = ()  # (from, to): the namespaced clock, odom
    executable: str = ""  # the node's name, or its managed variant's (lifecycle:=true)

    def __post_init__(self) -> None:
        if not self.executable:
            object.__setattr__(self, "executable", self.name)


def clock_topic(namespace: str, simulated: bool) -> str | None:
    """The clock topic of a graph in ``namespace`` on simulated time, when it is not
    ``/clock``: ``/clock`` is global, so two namespaced graphs in one domain (two robots) would
    each follow both plants' clocks; in a namespace it becomes ``/<namespace>/clock`` for all of
    the graph's nodes (``wmr bringup`` does the same)."""
    ns = namespace.strip("/")
    return f"/{ns}/clock" if ns and simulated else None


def parse_bool(name: str, text: str) -> bool:
    """A boolean launch argument: true/false or 1/0 (any case), as launch's conditions read it."""
    value = text.strip().lower()
    if value in ("true", "1"):
        return True
    if value in ("false", "0"):
        return False
    raise LaunchArgumentError(f"launch argument {name}: expected true or false, got {text!r}")


def check_arguments(args: Mapping[str, str]) -> dict[str, Any]:
    """Validated launch arguments (strings as launch gives them) -> typed values."""
    unknown = sorted(set(args) - {a.name for a in ARGUMENTS})
    if unknown:
        raise LaunchArgumentError(f"unknown launch argument(s): {', '.join(unknown)}")
    values = {a.name: args.get(a.name, a.default) for a in ARGUMENTS}
    trajectory = values["trajectory"].strip()
    if trajectory and trajectory not in PATHS:
        raise LaunchArgumentError(f"launch argument trajectory: unknown trajectory "
                                  f"{trajectory!r} (choose from {', '.join(PATHS)})")
    problem = namespace_problem(values["namespace"].strip())
    if problem:
        raise LaunchArgumentError(f"launch argument namespace: {problem}")
    params_file = values["params_file"].strip()
    if params_file and not os.path.isfile(params_file):
        raise LaunchArgumentError(f"launch argument params_file: no such file: {params_file}")
    port, address = values["foxglove_port"].strip(), values["foxglove_address"].strip()
    for name, given, check in (("foxglove_port", int(port) if port.isdigit() else port,
                                port_number), ("foxglove_address", address, bind_address)):
        try:
            if given != "":
                check(given)
        except ParameterError as exc:
            raise LaunchArgumentError(f"launch argument {name}: {exc}") from None
    return {"trajectory": trajectory, "lockstep": parse_bool("lockstep", values["lockstep"]),
            "feedback": _feedback(values),
            "namespace": values["namespace"].strip(), "params_file": params_file,
            "base": parse_bool("base", values["base"]),
            "lifecycle": parse_bool("lifecycle", values["lifecycle"]),
            "loopback": _loopback(values),
            "stamped_cmd_vel": (None if not values["stamped_cmd_vel"].strip() else
                                parse_bool("stamped_cmd_vel", values["stamped_cmd_vel"])),
            "autostart": parse_bool("autostart", values["autostart"]),
            "foxglove": parse_bool("foxglove", values["foxglove"]),
            "foxglove_port": int(port) if port else None, "foxglove_address": address}


def _loopback(values: Mapping[str, str]) -> bool:
    loopback = parse_bool("loopback", values["loopback"])
    if loopback and not parse_bool("base", values["base"]):
        raise LaunchArgumentError("launch argument loopback: needs base:=true (Nav2 drives the "
                                  "base on cmd_vel)")
    return loopback


def _feedback(values: Mapping[str, str]) -> str:
    feedback = values["feedback"].strip()
    if feedback not in FEEDBACKS:
        raise LaunchArgumentError(f"launch argument feedback: expected one of "
                                  f"{', '.join(FEEDBACKS)}, got {feedback!r}")
    if feedback != "truth" and parse_bool("base", values["base"]):
        raise LaunchArgumentError("launch argument feedback: needs the tracking graph "
                                  "(base:=true has no controllers to feed, and its diff_drive "
                                  "publishes wheel_odom itself)")
    return feedback


def feedback_remappings(node: str, feedback: str) -> tuple[tuple[str, str], ...]:
    """``node``'s remapping of ``odom`` to the ``feedback`` topic (none for the truth, and
    none for the nodes outside the loop: markers, a recorder)."""
    return (("odom", feedback),) if feedback != "truth" and node in FEEDBACK_NODES else ()


def node_parameters(node: str, args: Mapping[str, str], share: str) -> list[str | dict[str, Any]]:
    """The parameter sources of ``node``, lowest priority first (see the module docstring);
    ``share`` is the package's share folder (config/ in it)."""
    known = dict.fromkeys((*NODES, *BASE_NODES, VIEW_NODE))
    if node not in known:
        raise ValueError(f"unknown node {node!r} (choose from {', '.join(known)})")
    values = check_arguments(args)
    sources: list[str | dict[str, Any]] = [os.path.join(share, "config", "robot.yaml"),
                                           os.path.join(share, "config", "wmr_control.yaml")]
    if values["params_file"]:
        sources.append(values["params_file"])
    overrides: dict[str, Any] = ({"lockstep": values["lockstep"]} if node in CONTROL_NODES
                                 else {})
    if node != CLOCK_OWNER and (values["lockstep"] or values["loopback"]):
        overrides["use_sim_time"] = True
    if node == CLOCK_OWNER and values["loopback"]:
        overrides.update({"publish_clock": True, "map_frame": "map"})
    if node == "diff_drive":
        stamped = values["stamped_cmd_vel"]
        if stamped is None and values["loopback"]:
            stamped = False
        if stamped is not None:
            overrides["use_stamped_cmd_vel"] = stamped
    if node == VIEW_NODE:  # given: they win; left empty, the files decide
        if values["foxglove_port"] is not None:
            overrides["port"] = values["foxglove_port"]
        if values["foxglove_address"]:
            overrides["address"] = values["foxglove_address"]
    if node == "carrot" and values["trajectory"]:
        overrides["trajectory"] = values["trajectory"]
    if node == CLOCK_OWNER and not values["base"]:
        overrides.update(start_on_path(values, share))
    if node == CLOCK_OWNER and values["feedback"] == "wheel_odom":
        overrides["publish_wheel_odom"] = True
    if values["lifecycle"] and node in CONTROL_NODES:
        overrides["autostart"] = values["autostart"]
    sources.append(overrides)
    return sources


def start_on_path(values: Mapping[str, Any], share: str) -> dict[str, float]:
    """sim_plant's ``initial.*`` for the graph's trajectory (the launch argument, else the
    carrot's ``trajectory`` in the files), from the carrot's path keys and ``lead`` in the
    files; nothing when the user's params_file places the robot or no trajectory is known."""
    from wmr_control.sim.config import InitialPose  # numpy and the core: only when a plan is made
    from wmr_control.storage.params_files import read_ros_params

    files = [f for f in (os.path.join(share, "config", "wmr_control.yaml"),
                         values["params_file"]) if f and os.path.isfile(f)]
    carrot: dict[str, Any] = {}
    for f in files:
        carrot.update(read_ros_params(f, "carrot"))
    if values["params_file"] and any(k.startswith("initial.") for k in read_ros_params(
            values["params_file"], CLOCK_OWNER)):
        return {}
    trajectory = values["trajectory"] or carrot.get("trajectory", "")
    if trajectory not in PATHS:
        return {}
    path = make_path(trajectory, {k: v for k, v in carrot.items()
                                  if k.startswith(trajectory + ".")})
    lead = carrot.get("lead", InitialPose().lead)
    pose = InitialPose(lead=float(lead)).resolve(path)
    return {"initial.x": pose.x, "initial.y": pose.y, "initial.theta": pose.theta}


def plan(args: Mapping[str, str], share: str) -> list[NodePlan]:
    """Every node of the graph (the base's with ``base:=true``) with its namespace, parameter
    sources and, for a namespaced lockstep graph, its clock's remapping."""
    values = check_arguments(args)
    names = (*(BASE_NODES if values["base"] else NODES),
             *((VIEW_NODE,) if values["foxglove"] else ()))
    clock = clock_topic(values["namespace"], values["lockstep"] or values["loopback"])
    remappings = (("/clock", clock),) if clock else ()
    return [NodePlan(name, values["namespace"], node_parameters(name, args, share),
                     remappings + feedback_remappings(name, values["feedback"]),
                     executable(name, values["lifecycle"])) for name in names]


def executable(node: str, lifecycle: bool) -> str:
    """The executable of ``node``: its managed variant's with ``lifecycle`` (control nodes)."""
    return f"{node}_managed" if lifecycle and node in CONTROL_NODES else node
