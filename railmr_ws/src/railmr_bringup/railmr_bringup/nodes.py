"""The nodes' entry points: build the chain, hand each node shell its component, spin.

A node shell (``railmr_plant.plant_node.PlantNode``, ...) takes ``configure(mapping, settings) ->
setup``: it calls it once with its ROS parameters (the params file's sections) and its
``graph.*`` settings, and runs what it is handed. This module provides those ``configure``
functions: each builds the typed parameter root (:class:`railmr_loop.params.RailmrParams`, over
the shipped defaults) and the chain named by ``graph.controller`` (:func:`railmr_loop.chains.build_chain`,
the same composition the in-process engine runs) and returns the node's setup. It is the only
place where node shells meet composition code (as ros2_control hands a hardware component its
configuration; docs/architecture.md).

Console entry points (``railmr_ws/src/railmr_bringup/setup.py``): ``railmr_plant_node``,
``railmr_sensor_delay``, ``railmr_system_controller``, ``railmr_damper_controller``,
``railmr_mr_damper``, ``railmr_recorder`` and ``railmr_graph_composed --roles a,b,c`` (several
nodes in one process, one executor).
"""
from __future__ import annotations

import math
import sys
from collections.abc import Callable

from railmr_controller.controller_node import SystemControllerNode, SystemControllerSetup
from railmr_damper.damper_controller_node import DamperControllerNode, DamperControllerSetup
from railmr_damper.mr_damper_node import MRDamperNode, MRDamperSetup
from railmr_loop.chains import (
    DEFAULT_CHAIN,
    build_chain,
    chain_delay_steps,
    check_chain_name,
    delayed_accelerometer_consumers,
    is_semi_active,
    speed_consumers,
)
from railmr_loop.fault_tolerance import monitored
from railmr_loop.kernels.components import warm_up
from railmr_loop.params import RailmrParams
from railmr_msgs_py import topics as T
from railmr_msgs_py.errors import RailmrUserError
from railmr_msgs_py.node_runtime import GraphSettings
from railmr_msgs_py.node_runtime import main as run_main
from railmr_plant.delay_node import SensorDelayNode, SensorDelaySetup
from railmr_plant.plant import Plant
from railmr_plant.plant_node import PlantNode, PlantSetup


def chain_name(settings: GraphSettings) -> str:
    return check_chain_name(settings.controller or DEFAULT_CHAIN)


def _chain(mapping: dict, settings: GraphSettings):
    """The typed parameters and the chain; compiled kernels are loaded (or compiled) here, before the
    node announces itself ready, never inside a period."""
    params = RailmrParams.from_mapping(mapping)
    chain = build_chain(chain_name(settings), params)
    if chain.info.get("kernels"):
        seconds = warm_up(chain)
        print(f"railmr: chain {chain.name!r} on compiled kernels (loaded in {seconds:.2f} s)", file=sys.stderr,
              flush=True)
    return params, chain


def _speed_grid(chain, params: RailmrParams, role: str) -> tuple[float, ...] | None:
    """The design speeds (m/s) of a speed-scheduled chain, for the role that takes the vehicle speed
    (``None``: this role's controller is not scheduled and does not subscribe)."""
    if role not in speed_consumers(chain.name, params):
        return None
    return tuple(v / 3.6 for v in params.controller.schedule_speeds_kmh)


# ------------------------------------------------------------------ what each node is handed

def plant_setup(mapping: dict, settings: GraphSettings) -> PlantSetup:
    params = RailmrParams.from_mapping(mapping)
    name = chain_name(settings)
    plant = Plant(params.plant, semi_active=is_semi_active(name), seed=params.simulation.seed)
    return PlantSetup(plant=plant, chain_name=name, reliability=params.reliability,
                      speed_consumers=speed_consumers(name, params))


def sensor_delay_setup(mapping: dict, settings: GraphSettings) -> SensorDelaySetup:
    params = RailmrParams.from_mapping(mapping)
    name = chain_name(settings)
    sensing, _ = chain_delay_steps(name, params)
    return SensorDelaySetup(delay_steps=sensing, control_period_s=params.control_period_s,
                            reliability=params.reliability,
                            consumers=delayed_accelerometer_consumers(name, params))


def system_controller_setup(mapping: dict, settings: GraphSettings) -> SystemControllerSetup:
    params, chain = _chain(mapping, settings)
    # the observer chains' system controller with the accelerometer monitor (issue 16)
    controller = monitored(chain, params) or chain.system_controller
    return SystemControllerSetup(controller=controller, reliability=params.reliability,
                                 control_period_s=params.control_period_s,
                                 speed_grid_m_s=_speed_grid(chain, params, T.SYSTEM_CONTROLLER),
                                 sensing_delay_steps=chain.sensing_delay_steps)


def damper_controller_setup(mapping: dict, settings: GraphSettings) -> DamperControllerSetup:
    params, chain = _chain(mapping, settings)
    # the command is a coil current inside the damper's range, except for the test chain (unbounded)
    # and the ideal-actuator chains, whose "command" is the active force itself
    bounded = chain.damper_controller is not None and not chain.info.get("test_chain")
    limits = (params.damper.current_min_a, params.damper.current_max_a) if bounded else None
    at_controller = params.loop.actuation_delay_at == "damper_controller"
    return DamperControllerSetup(controller=chain.damper_controller, control_period_s=params.control_period_s,
                                 actuation_delay_steps=chain.actuation_delay_steps, current_limits=limits,
                                 reliability=params.reliability,
                                 output_delay_steps=chain.actuation_delay_steps if at_controller else 0,
                                 accelerometers=T.DAMPER_CONTROLLER in delayed_accelerometer_consumers(
                                     chain.name, params),
                                 speed_grid_m_s=_speed_grid(chain, params, T.DAMPER_CONTROLLER),
                                 driver_lag=_driver_lag(params))


def _driver_lag(params) -> float:
    """The current driver's first-order lag per period in the damper model (``MRDamperPair``), 0 for none."""
    tau = params.damper.driver_time_constant_s
    return math.exp(-params.control_period_s / tau) if tau > 0 else 0.0


def mr_damper_setup(mapping: dict, settings: GraphSettings) -> MRDamperSetup:
    params, chain = _chain(mapping, settings)
    if chain.actuator is None:
        raise RailmrUserError(f"chain {chain.name!r} has no actuator: no MR damper node needed")
    at_controller = params.loop.actuation_delay_at == "damper_controller"   # then commands act when stamped
    return MRDamperSetup(actuator=chain.actuator, control_period_s=params.control_period_s,
                         actuation_delay_steps=0 if at_controller else chain.actuation_delay_steps,
                         reliability=params.reliability)


#: role -> (node class, configure, console script)
NODES: dict[str, tuple[type, Callable, str]] = {
    T.PLANT: (PlantNode, plant_setup, "railmr_plant_node"),
    T.SENSOR_DELAY: (SensorDelayNode, sensor_delay_setup, "railmr_sensor_delay"),
    T.SYSTEM_CONTROLLER: (SystemControllerNode, system_controller_setup, "railmr_system_controller"),
    T.DAMPER_CONTROLLER: (DamperControllerNode, damper_controller_setup, "railmr_damper_controller"),
    T.MR_DAMPER: (MRDamperNode, mr_damper_setup, "railmr_mr_damper"),
}


def node_factory(role: str, *, name: str | None = None) -> Callable:
    """``() -> node`` of ``role`` with its ``configure`` (``name``: the ROS node name, default the role)."""
    cls, configure, _ = NODES[role]
    return lambda: cls(role=name or role, configure=configure)


# ------------------------------------------------------------------ console entry points

def _main(role: str, argv=None) -> int:
    return run_main([node_factory(role)], argv, name=NODES[role][2], local_roles=(role,))


def plant_main(argv=None) -> int:
    return _main(T.PLANT, argv)


def sensor_delay_main(argv=None) -> int:
    return _main(T.SENSOR_DELAY, argv)


def system_controller_main(argv=None) -> int:
    return _main(T.SYSTEM_CONTROLLER, argv)


def damper_controller_main(argv=None) -> int:
    return _main(T.DAMPER_CONTROLLER, argv)


def mr_damper_main(argv=None) -> int:
    return _main(T.MR_DAMPER, argv)


def composed_main(argv: list[str] | None = None) -> int:
    """``railmr_graph_composed --roles a,b,c --ros-args ...``: several nodes, one process, one executor."""
    argv = list(sys.argv if argv is None else argv)
    roles = []
    if "--roles" in argv:
        i = argv.index("--roles")
        roles = [r for r in argv[i + 1].split(",") if r]
        del argv[i:i + 2]
    unknown = [r for r in roles if r not in NODES]
    if unknown:
        print(f"railmr_graph_composed: error: unknown role(s) {', '.join(unknown)} (known: {', '.join(NODES)})",
              file=sys.stderr)
        return 2
    return run_main([node_factory(r) for r in roles], argv, name="railmr_graph_composed", local_roles=roles)


if __name__ == "__main__":
    sys.exit(composed_main())
