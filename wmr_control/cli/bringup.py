"""``wmr bringup``: the ROS graph in this process (the four nodes and a monitor, lockstep,
``/clock`` or wall time), its metrics, figure and bag; ``wmr bringup --base``: the simulated
diff-drive base driven on cmd_vel. The graph itself is :mod:`wmr_control.nodes.harness`."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import yaml

from wmr_control.base.names import namespace_problem
from wmr_control.base.spec import ParameterError, check_value
from wmr_control.cli.args import (
    CliError,
    assignments,
    file_values,
    refuse_idle,
    refuse_idle_surface,
    surface,
)
from wmr_control.cli.outputs import (
    check_outputs,
    json_bytes,
    write_output,
    write_plot,
)
from wmr_control.cli.progress import Progress
from wmr_control.cli.simulate import (
    PROGRESS_FROM_S,
    checked_duration,
    config_from_args,
    path_and_duration,
    report,
    run_parameters,
)
from wmr_control.graph.node_settings import PlantRates
from wmr_control.model.contact import surface_text
from wmr_control.model.odometry import relative_drift
from wmr_control.model.robot import ContactParams
from wmr_control.sim.loop import RunResult, run_metrics
from wmr_control.storage.bag import PARAMETERS_KEY
from wmr_control.storage.live_view import (
    LOCALHOST,
    LiveViewError,
    bind_address,
    port_number,
)


def live_options(args: argparse.Namespace, say: Callable[[str], None]) -> Any:
    """``--foxglove [PORT]`` and ``--foxglove-address`` checked, as the harness's LiveOptions
    (None without --foxglove); ``say`` prints the URL once the view serves."""
    if args.foxglove is None:
        refuse_idle(args, ("foxglove_address",), "without --foxglove")
        return None
    from wmr_control.nodes.harness import LiveOptions

    address = args.foxglove_address if args.foxglove_address is not None else LOCALHOST
    for option, check, value in (("--foxglove", port_number, args.foxglove),
                                 ("--foxglove-address", bind_address, address)):
        try:
            check(value)
        except ParameterError as exc:
            raise CliError(f"{option}: {exc}") from None

    def ready(bridge: Any) -> None:
        say(f"foxglove: {bridge.view.url} (Foxglove: Open connection, Foxglove WebSocket; "
            "layout docs/foxglove_layout.json)")

    return LiveOptions(port=args.foxglove, address=address, ready=ready)


def cmd_bringup(args: argparse.Namespace) -> int:
    if args.record == "":
        raise CliError("--record: empty bag name")
    if args.record:
        from wmr_control.storage.bag import prepare_output

        if os.path.exists(args.record) and not args.overwrite:
            prepare_output(args.record, overwrite=False)  # refused before anything starts
    if not args.record:
        refuse_idle(args, ("storage", "overwrite"), "without --record")
    bar: Progress | None = None  # the URL line goes above the bar once there is one

    def say(line: str) -> None:
        if bar is not None:
            bar.write(line)
        else:
            print(line, file=sys.stderr, flush=True)

    live = live_options(args, say)
    if args.base:  # the simulated diff-drive base, driven on cmd_vel (nodes/harness.py)
        refuse_idle(args, ("trajectory", "controller", "feedback", "csv", "plot"),
                    "with --base (it drives no path)")
        return cmd_base(args, live)
    refuse_idle(args, ("loopback",), "without --base (the tracking graph has no cmd_vel)")
    args.trajectory = args.trajectory or "lemniscate"
    problem = namespace_problem(args.namespace)
    if problem:
        raise CliError(f"--namespace: {problem}")
    if args.real_time_factor is not None:
        check_value("--real-time-factor", args.real_time_factor,
                    PlantRates.specs()["real_time_factor"])
    values = {**file_values(args.params_file), **assignments(args.set)}
    config = config_from_args(args, values, controller=args.controller)
    patches = surface(args.surface, args.params_file)
    refuse_idle_surface(patches, config.robot.contact.slips)
    path, duration = path_and_duration(args, values)
    checked_duration(config, duration, args.duration, args.trajectory)
    check_outputs(args.csv, args.json, args.plot)
    if args.real_time_factor is not None and args.lockstep:
        raise CliError("--lockstep runs as fast as it can: drop --real-time-factor")
    from wmr_control.nodes.harness import run_bringup
    ros_args = (["--ros-args", "--params-file", args.params_file]
                if args.params_file is not None else None)
    quiet = args.quiet or duration < PROGRESS_FROM_S
    mode = ("lockstep" if args.lockstep else
            f"/clock x{args.real_time_factor:g}" if args.real_time_factor is not None
            else "wall clock")
    if args.feedback != "truth":
        mode += f", closed on {args.feedback}"
    if not quiet:
        print(f"bringup: {args.trajectory} for {duration:g} s ({mode})", file=sys.stderr)
    record = None
    if args.record:
        record = {"output": args.record, "storage": args.storage, "overwrite": args.overwrite,
                  "custom_data": {PARAMETERS_KEY: yaml.safe_dump(run_parameters(config))}}
    bar = Progress(duration, "s", f"bringup {args.trajectory}", quiet=quiet)
    try:
        result = run_bringup(args.trajectory, duration, values, lockstep=args.lockstep,
                             real_time_factor=args.real_time_factor, namespace=args.namespace,
                             args=ros_args, progress=None if quiet else bar.fraction,
                             record=record, controller=args.controller, live=live,
                             managed=args.lifecycle, feedback=args.feedback,
                             surface=surface_text(patches))
    except LiveViewError as exc:  # --foxglove: a port in use
        raise CliError(str(exc)) from None
    except ParameterError as exc:  # --lifecycle: a node that did not configure
        raise CliError(f"invalid parameters: {exc}") from None
    except RuntimeError as exc:  # rclpy's RCLError, a graph that did not connect
        raise CliError(f"ROS: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                       ) from None
    finally:
        bar.close()
    if result.interrupted:
        print(f"wmr: interrupted after {result.sim_time:.3g} s: metrics of what ran",
              file=sys.stderr)
        duration = float(result.series["t"][-1]) if len(result.series["t"]) else 0.0
    if len(result.series["t"]) < 2:
        if result.interrupted:
            return 130  # stopped before the graph ran: nothing to report
        raise CliError("the graph produced no data (are all four nodes running?)")
    polyline = path.polyline(duration)
    metrics = run_metrics(result.series, config)
    run = RunResult(result.series, float("nan"), result.wall_time)
    report(args, config, run, metrics, duration,
            {"trajectory": args.trajectory, "mode": mode, "graph": "bringup"})
    if args.plot:
        write_plot(args.plot, result.series, polyline, f"{args.trajectory} (ROS graph, {mode})")
    if args.record:
        print(f"bag written to {args.record}")
    return 130 if result.interrupted else 0


def cmd_base(args: Any, live: Any = None) -> int:
    """``wmr bringup --base``: the simulated diff-drive base, driven on cmd_vel until Ctrl-C
    (or ``--duration``); then the distance driven and the wheel odometry's drift."""
    from wmr_control.nodes.harness import base_overrides, run_base  # rclpy: only here

    problem = namespace_problem(args.namespace)
    if problem:
        raise CliError(f"--namespace: {problem}")
    for option in ("csv", "plot", "record"):
        if getattr(args, option, None):
            raise CliError(f"--{option} is not available with --base (no carrot, no tracking "
                           "series): record the base with `wmr record` beside it")
    if args.real_time_factor is not None:
        check_value("--real-time-factor", args.real_time_factor,
                    PlantRates.specs()["real_time_factor"])
        if args.lockstep:
            raise CliError("--lockstep runs as fast as it can: drop --real-time-factor")
    if args.duration is not None and not (args.duration > 0 and np.isfinite(args.duration)):
        raise CliError(f"--duration must be a positive number of seconds, got {args.duration}")
    check_outputs(args.json)
    values = assignments(args.set)
    patches = surface(args.surface, args.params_file)
    if patches:  # sim_plant's own parameter (validated there, as every --set of the base)
        given = {**file_values(args.params_file), **values}
        contact = ContactParams().replace({k: v for k, v in given.items()
                                           if k.startswith("contact.")})
        refuse_idle_surface(patches, contact.slips)
        values["surface"] = surface_text(patches)
    if args.loopback:  # Nav2 Jazzy sends plain Twist by default
        values.setdefault("use_stamped_cmd_vel", False)
    try:
        base_overrides(values, args.lockstep, False)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    ros_args = ["--ros-args", "--params-file", args.params_file] if args.params_file else None
    if args.loopback and args.real_time_factor is None and not args.lockstep:
        args.real_time_factor = 1.0  # Nav2 on simulated time: the plant owns /clock
    mode = ("lockstep" if args.lockstep else f"/clock x{args.real_time_factor:g}"
            if args.real_time_factor is not None else "wall clock")
    if args.loopback:
        mode += ", map -> odom"
    ns = args.namespace.strip("/")
    topic = f"/{ns}/cmd_vel" if ns else "/cmd_vel"
    stamped = str(values.get("use_stamped_cmd_vel", True)).lower() not in ("false", "0")
    kind = "geometry_msgs/TwistStamped (frame base_link or empty)" if stamped else (
        "geometry_msgs/Twist")
    until = f"for {args.duration:g} s" if args.duration is not None else "until Ctrl-C"

    def started() -> None:
        print(f"base: sim_plant + pid_controller + diff_drive ({mode}) {until}: drive it "
              f"with {kind} on {topic}", file=sys.stderr, flush=True)

    try:
        result = run_base(args.duration, values, args.lockstep, args.real_time_factor,
                          args.namespace, ros_args, started, live, managed=args.lifecycle,
                          loopback=args.loopback)
    except ParameterError as exc:
        raise CliError(f"invalid parameters: {exc}") from None
    except LiveViewError as exc:
        raise CliError(str(exc)) from None
    except RuntimeError as exc:
        raise CliError(f"ROS: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                       ) from None
    truth, odom = result.truth, result.wheel_odom
    if len(truth) < 2:
        if result.interrupted:
            return 130
        raise CliError("the base produced no odometry (are its three nodes running?)")
    metrics = {"duration_s": result.sim_time if mode != "wall clock" else result.wall_time,
               "distance_m": float(np.sum(np.hypot(np.diff(truth[:, 0]),
                                                   np.diff(truth[:, 1])))),
               "final_x_m": float(truth[-1, 0]), "final_y_m": float(truth[-1, 1]),
               "final_theta_rad": float(truth[-1, 2]), **relative_drift(truth, odom)}
    print(f"base ({mode}): {metrics['distance_m']:.3f} m driven in "
          f"{metrics['duration_s']:.3g} s, now at ({metrics['final_x_m']:.3f}, "
          f"{metrics['final_y_m']:.3f}) m, {metrics['final_theta_rad']:.3f} rad")
    print(f"wheel odometry drift {1e3 * metrics['wheel_odom_drift_m']:.3f} mm (largest "
          f"{1e3 * metrics['wheel_odom_drift_max_m']:.3f} mm), heading "
          f"{metrics['wheel_odom_heading_drift_rad']:.2e} rad")
    if args.json:
        write_output(args.json, json_bytes({"run": {"graph": "base", "mode": mode},
                                             "metrics": metrics}))
        print(f"metrics written to {args.json}")
    return 130 if result.interrupted else 0
