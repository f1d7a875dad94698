<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hfv_control</name>
  <version>0.2.0</version>
  <description>
    Longitudinal hypersonic-vehicle simulator and the hybrid adaptive dynamic-inversion
    controller of Hu, Wang and Yang (Appl. Sci. 2022, 12, 11032): plant, disturbance
    injector, sliding-mode observer and controller nodes, bag recording, scoring and replay,
    Monte Carlo campaigns and linear stability margins of every law.
  </description>
  <maintainer email="hfv-control@example.org">hfv_control developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key below was checked against ros/rosdistro (rosdep/python.yaml, jazzy/distribution.yaml).
       rosbags, mcap, mcap-ros2-support, control (python-control), dask, distributed and numba have
       no rosdep key for Ubuntu 24.04: requirements-ros.txt installs them (docs/ros.md). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- numba (the compiled step, hfv_kernels) has no key here on purpose: rosdistro's python3-numba
       resolves on Ubuntu only for bionic and focal, so on noble (Jazzy) rosdep install would fail
       on it; requirements-ros.txt installs the tested 0.68.1 (docs/ros.md). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
