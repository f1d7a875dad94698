"""Entry points of the package's node executables (see :func:`hfv_ros.signals.launch`).

The plant and the injector are hfv_plant's nodes, which know only their own parameters (the
lower layer knows nothing of the laws). Their executables run them here, with every name a node
of the package declares, so that they refuse a typo in a parameter file or a ``-p`` as the
control side's nodes do, while one ``/**:`` file still serves the whole graph."""
from hfv_ros.signals import launch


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
    return _with_package_names("hfv_plant.plant_node")


def _disturbance_injector() -> int:
    return _with_package_names("hfv_plant.disturbance_node")


def _with_package_names(module: str) -> int:
    """``module``'s own ``main``, given every name the package's nodes declare; imported here,
    after the stop handlers, and not run after a Ctrl-C during the import, as :func:`launch` does."""
    import importlib
    from hfv_control.core.specs import NODE_PARAMETERS
    from hfv_ros.signals import stop_requested
    main = importlib.import_module(module).main
    return 0 if stop_requested() else main(known=NODE_PARAMETERS)
