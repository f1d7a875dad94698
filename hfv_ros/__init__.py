"""The ROS 2 plumbing every node of the package shares (the plant's and the control side's): the
contract bound to rclpy (messages, QoS), the parameter node base, diagnostics, the process policy
(environment, signals), a node's main loop, the realtime pacing. It imports hfv_plant's pure
modules (the schema, the topic contract) and never hfv_control."""
