"""wmr_control: a differential-drive robot tracking a moving carrot, after *A Motion Control
Scheme for a WMR based on Input-Output Feedback Linearization and PID*.

What a script needs, without ROS (each name is loaded at its first use, so ``import
wmr_control`` costs nothing)::

    from wmr_control import loop_config, make_path, run_closed_loop, run_metrics

    config = loop_config({"fbl.k_l": -40.0, "fbl.k_theta": -60.0})  # any `wmr simulate` key
    path = make_path("mixed")
    result = run_closed_loop(path, config, duration=40.0)
    metrics = run_metrics(result.series, config)
    print(f"{metrics['cross_track_rms_settled_m'] * 1e3:.2f} mm")

The layers below (``base`` … ``cli``) are importable as they are; these are the stable names.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> the module that defines it
_EXPORTS = {
    # the robot, its parameters and its plant (eq. 1-6)
    "RobotParams": "wmr_control.model.robot",
    "ChassisParams": "wmr_control.model.robot",
    "MotorParams": "wmr_control.model.robot",
    "DynamicPlant": "wmr_control.model.plant",
    "Pose": "wmr_control.model.plant",
    # paths and the carrot on them
    "PATHS": "wmr_control.paths.reference",
    "Path": "wmr_control.paths.reference",
    "make_path": "wmr_control.paths.reference",
    "carrot_at": "wmr_control.paths.clock",
    # the control laws (eq. 8-15)
    "FblParams": "wmr_control.control.fbl",
    "fbl_law": "wmr_control.control.fbl",
    "PidParams": "wmr_control.control.pid",
    "WheelSpeedPid": "wmr_control.control.pid",
    "CONTROLLERS": "wmr_control.control.outer_laws",
    # a run and its metrics
    "LoopConfig": "wmr_control.sim.config",
    "loop_config": "wmr_control.sim.config",
    "SimulationError": "wmr_control.sim.config",
    "RunResult": "wmr_control.sim.loop",
    "run_closed_loop": "wmr_control.sim.loop",
    "run_open_loop": "wmr_control.sim.loop",
    "run_metrics": "wmr_control.sim.loop",
    "tracking_metrics": "wmr_control.analysis.metrics",
    "format_metrics": "wmr_control.analysis.metrics",
    # errors
    "ParameterError": "wmr_control.base.spec",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'wmr_control' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next look-up is a plain one
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
