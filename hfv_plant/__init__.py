"""The lower layer: the vehicle model, disturbances, actuator, sensors, RK4 and the plant stepper,
the parameter schema and the topic contract (pure numpy, no ROS), and the plant and
disturbance-injector nodes (on the shared ROS plumbing, :mod:`hfv_ros`).

Nothing here imports :mod:`hfv_control`.
"""
