"""Launch a flight: the four hfv_control nodes, and a recorder with ``bag:=`` (a ROS 2 Jazzy install).

    ros2 launch hfv_control hfv_sim.launch.py
    ros2 launch hfv_control hfv_sim.launch.py scenario:=paper_ideal law:=nominal seed:=3
    ros2 launch hfv_control hfv_sim.launch.py scenario:=/path/to/my_scenario.yaml namespace:=veh1
    ros2 launch hfv_control hfv_sim.launch.py bag:=bags/run1 mode:=realtime duration_s:=10

What the nodes read, later winning: the scenario's file (``scenario:=``, a name of the package's
``config/`` or a path), ``params_file:=`` (optional, read after it, as ``hfv-sim --params-file``),
then the arguments ``law``, ``seed``, ``duration_s`` and ``mode`` when given (empty: the file's).
Every node reads the same values; each takes those it declares.

The plant waits for the controller's and the injector's ``ready`` (and the recorder's, with
``bag:=``) before its first step, flies the flight and exits. Its exit ends the launch: at once
when it failed, else once the recorder has closed its bag (at most ``RECORDER_GRACE_S`` later).
A flight that did not complete (diverged, a clash, a realtime flight that missed its rate) makes
``ros2 launch`` exit 1, as does any other node that exits with an error (a refused parameter
file), naming it. Tune live meanwhile, e.g. ``ros2 param set /controller cascade.w_theta 3.0``
(or ``hfv-param``). A second vehicle in the same domain needs its own ``namespace:=`` and
``publish_clock:=false`` (one /clock per graph). ``use_sim_time:=true`` gives every node's ROS
clock the plant's /clock (the loop never needs it; log stamps stay wall time).
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler, TimerAction
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = "hfv_control"
#: The executables (and node names) of the loop besides the plant.
NODES = ("disturbance_injector", "observer", "controller")
WAIT = ["controller", "disturbance_injector"]
#: Launch arguments that set one parameter of every node when given, and the type each is read as.
OVERRIDES = {"law": str, "seed": int, "duration_s": float, "mode": str}
#: How long after a completed flight the launch waits for the recorder to close its bag.
RECORDER_GRACE_S = 30.0


class FlightFailed(RuntimeError):
    """Raised from an exit handler: launch then shuts down and ``ros2 launch`` exits 1."""


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="paper_harsh",
                              description="the scenario: a name of the package's config/ folder (paper_harsh,"
                                          " paper_ideal, paper_command, paper_realistic) or a parameter file's path"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="a ROS 2 parameter file read after the scenario's (empty: none)"),
        *[DeclareLaunchArgument(name, default_value="", description=f"{name} of the flight (empty: the scenario's)")
          for name in OVERRIDES],
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the nodes and their (relative) loop topics"),
        DeclareLaunchArgument("bag", default_value="", description="record the flight into this bag (empty: no)"),
        DeclareLaunchArgument("publish_clock", default_value="true",
                              description="publish /clock from this plant (false for every vehicle but one)"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="every node's ROS clock from /clock (the loop never needs it)"),
        OpaqueFunction(function=flight),
    ])


def scenario_file(scenario: str, share: str) -> str:
    """A scenario name's file in the package's config/, or ``scenario`` itself when it is a path."""
    if os.sep in scenario or scenario.endswith((".yaml", ".yml")):
        if not os.path.isfile(scenario):
            raise FlightFailed(f"scenario:={scenario}: no such file")
        return scenario
    path = os.path.join(share, "config", f"{scenario}.yaml")
    if not os.path.isfile(path):
        names = sorted(f[:-5] for f in os.listdir(os.path.join(share, "config")) if f.endswith(".yaml"))
        raise FlightFailed(f"scenario:={scenario}: not one of {', '.join(names)} (or give a file's path)")
    return path


def overrides(get) -> dict:
    """The values of the launch arguments given (``get(name)``: the argument's text)."""
    out = {}
    for name, kind in OVERRIDES.items():
        text = get(name).strip()
        if not text:
            continue
        try:
            out[name] = kind(text)
        except ValueError:
            raise FlightFailed(f"{name}:={text}: not {'an integer' if kind is int else 'a number'}") from None
    return out


def flight(context, *args, **kwargs):
    """The nodes, built once the arguments are known (a parameter is given only when its argument is)."""
    get = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    files = [scenario_file(get("scenario"), FindPackageShare(PACKAGE).perform(context))]
    if get("params_file"):
        files.append(get("params_file"))
    common = dict(package=PACKAGE, namespace=get("namespace"), output="screen", emulate_tty=True)
    given = {**overrides(get), "use_sim_time": get("use_sim_time").lower() == "true"}
    bag = get("bag")
    plant_own = {"publish_clock": get("publish_clock").lower() == "true",
                 "lockstep.wait_for": WAIT + (["recorder"] if bag else [])}
    plant = Node(executable="plant", name="plant", parameters=[*files, given, plant_own], **common)
    others = [Node(executable=name, name=name, parameters=[*files, given], **common) for name in NODES]
    recorder = (Node(executable="recorder", name="recorder",
                     parameters=[*files, given, {"recorder.bag_dir": bag}], **common) if bag else None)
    exited: dict[str, int] = {}  # the plant's and the recorder's exit statuses, as they come
    handlers = [RegisterEventHandler(OnProcessExit(target_action=plant,
                                                   on_exit=after_plant(recorder is not None, exited)))]
    handlers += [RegisterEventHandler(OnProcessExit(target_action=n, on_exit=on_error)) for n in others]
    if recorder is not None:
        handlers.append(RegisterEventHandler(OnProcessExit(target_action=recorder, on_exit=after_recorder(exited))))
    return [plant, *others, *([recorder] if recorder is not None else []), *handlers]


def after_plant(recording: bool, exited: dict[str, int]):
    """The plant's exit ends the launch: a failed flight at once, and as a failure; a completed
    one once the recorder has closed its bag (at once if it already has)."""
    def handle(event, context):
        exited["plant"] = event.returncode
        if context.is_shutdown:  # stopped (Ctrl-C): nothing to wait for
            return None
        if event.returncode != 0:
            raise FlightFailed(f"{event.process_name} exited with status {event.returncode}: the flight did not"
                               " complete (its log above says why)")
        if recording and "recorder" not in exited:  # a failure if the bag is not closed by then: exit 1
            return [TimerAction(period=RECORDER_GRACE_S, actions=[OpaqueFunction(function=recorder_late)])]
        return [EmitEvent(event=Shutdown(reason="the plant finished the flight" + (
            " and its bag is closed" if recording else "")))]
    return handle


def recorder_late(context):
    raise FlightFailed(f"the recorder did not close its bag within {RECORDER_GRACE_S:g} s of the flight's end")


def after_recorder(exited: dict[str, int]):
    """The recorder exits once it has closed the flight's bag: the launch ends then if the plant
    has exited, else the plant's exit ends it (a failed flight's bag closes at the plant's end
    report, which comes before the plant's own exit status: shutting down here would end a
    failed flight's launch with 0)."""
    def handle(event, context):
        exited["recorder"] = event.returncode
        if context.is_shutdown:
            return None
        if event.returncode != 0:
            raise FlightFailed(f"{event.process_name} exited with status {event.returncode}")
        if "plant" not in exited:
            return None
        return [EmitEvent(event=Shutdown(reason="the flight is over and its bag closed"))]
    return handle


def on_error(event, context):
    """A node other than the plant that exits with an error (a refused parameter file, a clash)
    ends the launch, naming it: the plant would otherwise wait for its ``ready`` for ever."""
    if event.returncode != 0 and not context.is_shutdown:
        raise FlightFailed(f"{event.process_name} exited with status {event.returncode}")
    return None
