"""Entry points of the package's node executables (see :func:`hfv_plant.ros.signals.launch`).

The plant and the injector are hfv_plant's nodes, which know only their own parameters (the
lower layer knows nothing of the laws). Their executables run them here, with every name a node
of the package declares, so that they refuse a typo in a parameter file or a ``-p`` as the
control side's nodes do, while one ``/**:`` file still serves the whole graph."""
from hfv_plant.ros.signals import launch


def plant() -> int:
    return launch("hfv_control.ros.entry", "_plant")


def disturbance_injector() -> int:
    return launch("hfv_control.ros.entry", "_disturbance_injector")


def observer() -> int:
    return launch("hfv_control.ros.observer_node")


def controller() -> int:
    return launch("hfv_control.ros.controller_node")


def recorder() -> int:
    return launch("hfv_control.ros.recorder_node")


def _plant() -> int:
    from hfv_plant.plant_node import PlantNode
    return _lower_node(PlantNode)


def _disturbance_injector() -> int:
    from hfv_plant.disturbance_node import DisturbanceInjector
    return _lower_node(DisturbanceInjector)


def _lower_node(factory) -> int:
    from hfv_control.core.specs import NODE_PARAMETERS
    from hfv_plant.ros.signals import stop_requested
    from hfv_plant.ros.spin import run_node
    if stop_requested():  # a Ctrl-C while the node's module was imported: as launch() does
        return 0
    return run_node(factory, known=NODE_PARAMETERS)
