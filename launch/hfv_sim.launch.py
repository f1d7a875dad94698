"""Launch the four hfv_control nodes on one parameter file (a real ROS 2 Jazzy install).

    ros2 launch hfv_control hfv_sim.launch.py
    ros2 launch hfv_control hfv_sim.launch.py params_file:=/path/to/my_scenario.yaml namespace:=veh1
    ros2 launch hfv_control hfv_sim.launch.py bag:=bags/run1          # record the whole flight too

Every node reads the same file (its ``/**`` section holds the model, the others their own
parameters). The plant waits for the controller's and the injector's ``ready`` (and the
recorder's, with ``bag:=``) before its first step, flies the scenario (``mode`` from the
file) and exits when the flight is over; the whole launch then shuts down, as it does when
any node exits with an error (a refused parameter file, a clash), naming it, instead of
leaving the plant waiting. Tune live
meanwhile, e.g. ``ros2 param set /controller cascade.w_theta 3.0``. A second vehicle in the
same domain needs its own ``namespace:=`` and ``publish_clock:=false`` (one /clock per graph).
``use_sim_time:=true`` gives every node the plant's /clock for its clock and log stamps (the
argument, default false, wins over a ``use_sim_time`` in the parameter file).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition, UnlessCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = "hfv_control"
#: The executables (and node names) of the loop besides the plant.
NODES = ("disturbance_injector", "observer", "controller")
WAIT = ["controller", "disturbance_injector"]


def generate_launch_description() -> LaunchDescription:
    params_file = LaunchConfiguration("params_file")
    namespace = LaunchConfiguration("namespace")
    bag = LaunchConfiguration("bag")
    recording = PythonExpression(["'", bag, "' != ''"])
    clock = {"publish_clock": PythonExpression(["'", LaunchConfiguration("publish_clock"), "' == 'true'"])}
    # after params_file: the argument (default false) decides use_sim_time for every node
    sim_time = {"use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)}
    common = dict(package=PACKAGE, namespace=namespace, output="screen", emulate_tty=True)
    plants = [Node(executable="plant", name="plant", condition=UnlessCondition(recording),
                   parameters=[params_file, clock, sim_time], **common),
              Node(executable="plant", name="plant", condition=IfCondition(recording),
                   parameters=[params_file, clock, sim_time, {"lockstep.wait_for": WAIT + ["recorder"]}], **common)]
    others = [Node(executable=name, name=name, parameters=[params_file, sim_time], **common) for name in NODES]
    recorder = Node(executable="recorder", name="recorder", condition=IfCondition(recording),
                    # launch_ros reads a substitution's value as YAML: untyped, bag:=20241217 would
                    # reach the recorder as an integer
                    parameters=[params_file, sim_time, {"recorder.bag_dir": ParameterValue(bag, value_type=str)}],
                    **common)
    return LaunchDescription([
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution([FindPackageShare(PACKAGE), "config", "paper_harsh.yaml"]),
            description="ROS 2 parameter file read by every node (default: the paper's harsh scenario)"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the nodes and their (relative) loop topics"),
        DeclareLaunchArgument("bag", default_value="", description="record the flight into this bag (empty: no)"),
        DeclareLaunchArgument("publish_clock", default_value="true",
                              description="publish /clock from this plant (false for every vehicle but one)"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="every node's clock and log stamps from /clock (the loop never needs it)"),
        *plants, *others, recorder,
        *[RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=_shutdown_after_plant)) for plant in plants],
        *[RegisterEventHandler(OnProcessExit(target_action=node, on_exit=_shutdown_on_error))
          for node in (*others, recorder)],
    ])


def _shutdown_after_plant(event, context):
    """The plant's exit ends the launch: the flight is over, or it failed (saying so)."""
    reason = ("the plant finished the flight" if event.returncode == 0
              else f"{event.process_name} exited with status {event.returncode}")
    return [EmitEvent(event=Shutdown(reason=reason))]


def _shutdown_on_error(event, context):
    """A node other than the plant that exits with an error (a refused parameter file, a clash)
    ends the launch, naming it: the plant would otherwise wait for its ``ready`` for ever."""
    if event.returncode != 0:
        return [EmitEvent(event=Shutdown(reason=f"{event.process_name} exited with status {event.returncode}"))]
    return None
