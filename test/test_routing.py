"""Key routing (wmr_control.graph.routing): every routed key reaches a parameter its node declares,
and every node parameter a simulate/base key stands for is routed to it."""

import pytest

from wmr_control.base.spec import ParameterError, split_groups
from wmr_control.graph.routing import BASE_ROUTES, GRAPH_ROUTES, Route, route_keys
from wmr_control.nodes.carrot import Carrot
from wmr_control.nodes.diff_drive import DiffDrive
from wmr_control.nodes.fbl_controller import FblController
from wmr_control.nodes.pid_controller import PidController
from wmr_control.nodes.sim_plant import SimPlant
from wmr_control.paths.reference import PATHS, path_fields
from wmr_control.sim.config import all_specs, loop_config

NODES = {"sim_plant": SimPlant, "carrot": Carrot, "fbl_controller": FblController,
         "pid_controller": PidController, "diff_drive": DiffDrive}


def test_a_route_keeps_strips_or_renames():
    route = Route(kept=("chassis", "linear.x"), stripped=("pid",), exact={"initial.lead": "lead"})
    assert route.name_for("chassis.mass") == "chassis.mass"
    assert route.name_for("linear.x.max_velocity") == "linear.x.max_velocity"
    assert route.name_for("pid.kp") == "kp"
    assert route.name_for("initial.lead") == "lead"
    assert route.name_for("initial.x") is None
    assert route.name_for("chassisx.mass") is None and route.name_for("pid") is None
    routed = route_keys({"chassis.mass": 80.0, "pid.kp": 3.0, "sim.physics_dt": 0.001},
                        {"a": route, "b": Route(kept=("chassis",))})
    assert routed == {"a": {"chassis.mass": 80.0, "kp": 3.0}, "b": {"chassis.mass": 80.0}}
    with pytest.raises(KeyError, match="sim.physics_dt"):
        route_keys({"sim.physics_dt": 0.001}, {"a": route}, unknown=KeyError)


def test_split_groups_refuses_a_key_of_no_group():
    split = split_groups({"pid.kp": 1.0, "lemniscate.size": 2.0}, ("pid", "fbl"), PATHS)
    assert split == {"pid": {"pid.kp": 1.0}, "fbl": {}}
    with pytest.raises(ParameterError, match="unknown parameter 'pidd.kp'"):
        split_groups({"pidd.kp": 1.0}, ("pid",))
    with pytest.raises(ParameterError, match="unknown parameter 'pidd.kp'"):
        loop_config({"pidd.kp": 1.0})


@pytest.fixture
def declared(context):
    nodes = {name: cls(context=context) for name, cls in NODES.items()}
    yield {name: node for name, node in nodes.items()}
    for node in nodes.values():
        node.destroy_node()


def test_every_routed_key_is_a_parameter_its_node_declares(declared):
    """Graph: every wmr simulate key; base: every name a base node declares (--set keys)."""
    keys = [*all_specs(), *(k for name in PATHS for k in path_fields(name))]
    base_keys = [name for node in BASE_ROUTES
                 for name in declared[node].list_parameters([], 10).names]
    for table, values in ((GRAPH_ROUTES, keys), (BASE_ROUTES, base_keys)):
        for node, names in route_keys(dict.fromkeys(values, 0.0), table).items():
            for name in names:
                assert declared[node].has_parameter(name), (node, name)
    routed = route_keys(dict.fromkeys(keys, 0.0), GRAPH_ROUTES)
    assert {"rho", "chassis.mass", "kanayama.k_x"} <= set(routed["fbl_controller"])
    assert {"kp", "period", "motor.current_limit"} <= set(routed["pid_controller"])


@pytest.mark.parametrize("key, owners", [
    ("motor.dead_zone", {"sim_plant", "fbl_controller", "pid_controller"}),
    ("fbl.rho", {"fbl_controller"}), ("pid.kp", {"pid_controller"}),
    ("kanayama.k_x", {"fbl_controller"}), ("lemniscate.size", {"carrot"}),
    ("sim.physics_dt", set()),  # mapped onto rates by bringup, not routed
])
def test_graph_owners(key, owners):
    routed = route_keys({key: 1.0}, GRAPH_ROUTES)
    assert {node for node, names in routed.items() if names} == owners
