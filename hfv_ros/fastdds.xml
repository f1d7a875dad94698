<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings for every hfv_control process (hfv_ros.environment sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file unless it is already set).

  heartbeatPeriod 0.1 s (Fast DDS default: 3 s). A reliable, volatile reader that
  joins a running flight (a restarted controller or observer, `ros2 topic echo`)
  is only served once the writer's heartbeat reaches it: with the default it
  received nothing for seconds, often for the rest of a 10 s realtime flight
  (measured here, Fast DDS 2.14; README "A restarted node"). On loopback the
  extra heartbeats cost nothing measurable.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="hfv_control_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
