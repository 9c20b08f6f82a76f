"""config/wmr_control.yaml is current and loads into the real nodes with config/robot.yaml."""

import importlib.util
from pathlib import Path

import pytest
import rclpy

REPO = Path(__file__).resolve().parents[1]


def load_tool():
    spec = importlib.util.spec_from_file_location("node_config", REPO / "tools" / "node_config.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_node_config_is_current():
    """Regenerate with: .venv/bin/python tools/node_config.py --update"""
    assert (REPO / "config" / "wmr_control.yaml").read_text() == load_tool().render()


@pytest.fixture
def context_with_files(tmp_path):
    override = tmp_path / "override.yaml"
    override.write_text("/**:\n  ros__parameters:\n    chassis:\n      mass: 95.0\n"
                        "fbl_controller:\n  ros__parameters:\n    k_l: -25.0\n")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["--ros-args",
                                  "--params-file", str(REPO / "config" / "robot.yaml"),
                                  "--params-file", str(REPO / "config" / "wmr_control.yaml"),
                                  "--params-file", str(override)])
    yield ctx
    rclpy.try_shutdown(context=ctx)


def is_managed_class(cls):
    """The managed variant (nodes.lifecycle): its settings wait for configure."""
    from rclpy.lifecycle import LifecycleNode
    return issubclass(cls, LifecycleNode)


def test_params_files_reach_every_node(context_with_files):
    tool = load_tool()
    for name, module in tool.NODES.items():
        cls = next(getattr(module, a) for a in dir(module)
                   if isinstance(getattr(module, a), type)
                   and getattr(module, a).__module__ == module.__name__
                   and issubclass(getattr(module, a), rclpy.node.Node)
                   and not is_managed_class(getattr(module, a)))
        node = cls(context=context_with_files)
        try:
            assert node.get_name() == name
            if node.has_parameter("chassis.mass"):
                assert node.get_parameter("chassis.mass").value == 95.0
                assert node.params.settings.chassis.mass == 95.0
            if name == "fbl_controller":
                assert node.params.settings.fbl.k_l == -25.0
        finally:
            node.destroy_node()
