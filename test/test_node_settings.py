"""ROS parameters of the nodes the way ros2 param uses them: types never change, advertised
ranges are true, and a dump of ours loads back (issue 9)."""

import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_dict_from_yaml_file, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import spin_until

from wmr_control.base.spec import check_value
from wmr_control.nodes.carrot import Carrot
from wmr_control.nodes.diff_drive import DiffDrive
from wmr_control.nodes.fbl_controller import FblController
from wmr_control.nodes.markers import Markers
from wmr_control.nodes.pid_controller import PidController
from wmr_control.nodes.sim_plant import SimPlant

NODES = {"sim_plant": SimPlant, "carrot": Carrot, "fbl_controller": FblController,
         "pid_controller": PidController, "markers": Markers, "diff_drive": DiffDrive}


@pytest.fixture
def rig(context):
    """A node factory and a parameter client talking to it over the set-parameters service."""
    made = []

    def make(name, **kwargs):
        node = NODES[name](context=context, **kwargs)
        caller = rclpy.create_node(f"caller_{name}", context=context)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(node)
        ex.add_node(caller)
        client = AsyncParameterClient(caller, name)
        assert client.wait_for_services(timeout_sec=5.0)
        made.extend([node, caller])
        return node, client, ex

    yield make
    for n in made:
        n.destroy_node()


def call(ex, future):
    assert spin_until(ex, future.done, timeout=5.0)
    return future.result()


def test_a_number_for_a_double_is_stored_as_a_double(rig):
    fbl, client, ex = rig("fbl_controller")
    results = call(ex, client.set_parameters([Parameter("k_l", value=-20)])).results
    assert results[0].successful
    assert fbl.get_parameter("k_l").type_ == Parameter.Type.DOUBLE  # ros2 param get: Double
    assert fbl.get_parameter("k_l").value == -20.0
    # what ros2 param load's YAML 1.1 makes of a dumped 1e-06
    results = call(ex, client.set_parameters([Parameter("motor.viscous_friction",
                                                        value="1e-06")])).results
    assert results[0].successful, results[0].reason
    assert fbl.get_parameter("motor.viscous_friction").type_ == Parameter.Type.DOUBLE
    assert fbl.params.settings.motor.viscous_friction == 1e-06
    results = call(ex, client.set_parameters([Parameter("rho", value="wide")])).results
    assert not results[0].successful and "rho" in results[0].reason


def test_initial_integers_are_stored_as_doubles(context):
    plant = SimPlant(context=context, parameter_overrides=[Parameter("chassis.mass", value=90)])
    try:
        assert plant.get_parameter("chassis.mass").type_ == Parameter.Type.DOUBLE
    finally:
        plant.destroy_node()


@pytest.mark.parametrize("name", NODES)
def test_advertised_ranges_are_accepted_at_both_ends(rig, name):
    """A FloatingPointRange is inclusive: both ends of every advertised range pass the
    parameter's own check (cross-checks with other values aside); a parameter with an exclusive
    bound advertises no range."""
    node, client, ex = rig(name)
    specs = node.params.specs
    ranged = 0
    for d in call(ex, client.describe_parameters(sorted(specs))).descriptors:
        spec = specs[d.name]
        if not d.floating_point_range:
            continue
        assert not (spec.min_exclusive or spec.max_exclusive), d.name
        ranged += 1
        r = d.floating_point_range[0]
        for end in (r.from_value, r.to_value):
            check_value(d.name, end, spec)  # raises ParameterError if refused
    assert ranged > 0


@pytest.mark.parametrize("name", NODES)
def test_a_dump_loads_back(rig, tmp_path, name):
    """ros2 param dump (list + get + yaml.dump, as ros2param does) then ros2 param load
    (rclpy's AsyncParameterClient.load_parameter_file) of the unmodified file."""
    node, client, ex = rig(name)
    names = sorted(call(ex, client.list_parameters()).result.names)
    values = call(ex, client.get_parameters(names)).values
    tree: dict = {}
    for key, value in zip(names, values, strict=True):
        *parents, leaf = key.split(".")
        branch = tree
        for p in parents:
            branch = branch.setdefault(p, {})
        branch[leaf] = parameter_value_to_python(value)
    dump = tmp_path / "dump.yaml"
    dump.write_text(yaml.dump({f"/{name}": {"ros__parameters": tree}},
                              default_flow_style=False))
    before = {n: node.get_parameter(n).value for n in node.params._names}
    results = call(ex, client.load_parameter_file(str(dump))).results
    loaded = list(parameter_dict_from_yaml_file(str(dump)).values())  # the order load sets
    ours = [(p.name, r) for p, r in zip(loaded, results, strict=True)
            if p.name in node.params._names]
    assert ours and all(r.successful for _, r in ours), [(n, r.reason) for n, r in ours
                                                          if not r.successful]
    assert {n: node.get_parameter(n).value for n in node.params._names} == before


def test_a_read_at_start_parameter_keeps_its_value(rig):
    plant, client, ex = rig("sim_plant")
    same = call(ex, client.set_parameters([Parameter("lockstep", value=False)])).results[0]
    assert same.successful
    changed = call(ex, client.set_parameters([Parameter("lockstep", value=True)])).results[0]
    assert not changed.successful and "read at start" in changed.reason
    assert plant.lockstep is False


def test_fbl_rate_advertises_its_exclusive_bound_in_words(rig):
    fbl, client, ex = rig("fbl_controller")
    rate = call(ex, client.describe_parameters(["rate"])).descriptors[0]
    assert not rate.floating_point_range and "> 30" in rate.description


def test_pid_voltage_limit_cannot_exceed_the_supply(rig):
    pid, client, ex = rig("pid_controller")
    result = call(ex, client.set_parameters([Parameter("voltage_limit", value=100.0)])).results[0]
    assert not result.successful and "voltage_limit" in result.reason
    assert pid.pid.right.limit <= 48.0
