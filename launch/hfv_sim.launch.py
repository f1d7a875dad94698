"""Launch the four hfv_control nodes on one parameter file (a real ROS 2 Jazzy install).

    ros2 launch hfv_control hfv_sim.launch.py
    ros2 launch hfv_control hfv_sim.launch.py params_file:=/path/to/my_scenario.yaml namespace:=hfv1

Every node reads the same file (its ``/**`` section holds the model, the others
their own parameters). The plant waits for the controller's and the injector's
``ready`` before its first step, flies the scenario in lockstep (``mode`` from
the file) and exits when the flight is over; the whole launch then shuts down.
Tune live meanwhile, e.g. ``ros2 param set /controller cascade.w_theta 3.0``.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = "hfv_control"
#: The executables (and node names) of the loop, in the order they are started.
NODES = ("plant", "disturbance_injector", "observer", "controller")


def generate_launch_description() -> LaunchDescription:
    params_file = LaunchConfiguration("params_file")
    namespace = LaunchConfiguration("namespace")
    nodes = [Node(package=PACKAGE, executable=name, name=name, namespace=namespace, parameters=[params_file],
                  output="screen", emulate_tty=True)
             for name in NODES]
    return LaunchDescription([
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution([FindPackageShare(PACKAGE), "config", "paper_harsh.yaml"]),
            description="ROS 2 parameter file read by every node (default: the paper's harsh scenario)"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the four nodes and their (relative) topics"),
        *nodes,
        RegisterEventHandler(OnProcessExit(target_action=nodes[0], on_exit=[
            EmitEvent(event=Shutdown(reason="the plant finished the flight"))])),
    ])
