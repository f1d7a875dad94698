"""The full parameter schema: plant side plus controller, observer and metrics.

These names are used verbatim by ``hfv-sim --set``, the YAML files in
``config/`` and the ROS nodes' declared parameters.
"""
from __future__ import annotations

from hfv_plant.specs import PLANT_SPECS
from hfv_plant.schema import ParamSpec, Schema

from hfv_control.core.base import LAWS
from hfv_control.core.observer import FORMS, SWITCHINGS

REFERENCE_SPECS = (
    ParamSpec("theta_c_deg", "double", 3.27, "deg", "pitch-angle command theta_c", -30.0, 30.0),
    ParamSpec("alpha_c_deg", "double", 0.0, "deg", "angle-of-attack command alpha_c (no law flies it; the alpha and mu"
              " channels are scored against it)", -30.0, 30.0),
    ParamSpec("q_c_deg_s", "double", 0.0, "deg/s", "pitch-rate command q_c (paper_literal only; scored)",
              -100.0, 100.0),
)

LAW_SPECS = (
    ParamSpec("law", "string", "hybrid", "", "control law", choices=tuple(LAWS)),
    ParamSpec("cascade.w_theta", "double", 2.0, "1/s", "outer (theta) loop bandwidth", 0.0, 1.0e3, low_open=True),
    ParamSpec("cascade.w_q", "double", 20.0, "1/s", "inner (q) loop bandwidth", 0.0, 1.0e4, low_open=True),
    ParamSpec("cascade.dhat_dot_tau_steps", "double", 2.0, "control periods",
              "time constant of the filtered derivative of dhat, in periods h", 0.0, 1.0e4),
    ParamSpec("literal.k", "double_array", (40.0, 0.6, 40.0), "1/s",
              "paper_literal gains K = diag(w_alpha, w_q, w_theta) of eq. 15", 0.0, 1.0e4, length=3),
    ParamSpec("adaptive.r1", "double_array", (0.5, 0.5, 0.5), "", "adaptation gains R1 = diag(r1) for Theta1",
              0.0, 1.0e4, length=3),
    ParamSpec("adaptive.r2", "double", 20.0, "", "adaptation gain R2 for Theta2", 0.0, 1.0e4),
    ParamSpec("adaptive.q0", "double", 10.0, "", "Lyapunov weight: Am^T P + P Am = -q0 I", 0.0, 1.0e6, low_open=True),
    ParamSpec("adaptive.p_source", "string", "auto", "",
              "lyapunov: solve for P; paper: the paper's P = diag(15, 2, 0); auto: paper for paper_literal"
              " (its closed loop has a pole at 0, so no Lyapunov P exists), lyapunov otherwise",
              choices=("auto", "lyapunov", "paper")),
    ParamSpec("adaptive.theta2_min", "double", 0.5, "", "projection: lower bound of Theta2", 0.0, 1.0),
    ParamSpec("adaptive.theta2_max", "double", 2.0, "", "projection: upper bound of Theta2", 1.0, 100.0),
    ParamSpec("adaptive.theta1_max", "double_array", (1.0, 1.0, 1.0), "",
              "projection: bound of each |Theta1_i| (alpha, q, theta; one number bounds all three)", 0.0, 100.0,
              length=3),
    ParamSpec("adaptive.hedging", "bool", True, "",
              "pseudo-control hedging: the reference model is driven without the part of the command the"
              " law's actuator model (model.actuator) says was not flown; no effect with an ideal model;"
              " false flies the paper's law as printed"),
    ParamSpec("adaptive.sigma", "double", 0.0, "1/s",
              "sigma-modification: leakage rate of Theta1 toward 0 and Theta2 toward 1 (0: none, the paper's law)",
              0.0, 1.0e4),
    ParamSpec("adaptive.emod", "double", 0.0, "",
              "e-modification: leakage R |B0^T P e1| of Theta1 toward 0 and Theta2 toward 1, times this gain"
              " (0: none, the paper's law)", 0.0, 1.0e4),
)

OBSERVER_SPECS = (
    ParamSpec("observer.phi", "double_array", (2.0, 2.0, 2.0), "rad/s, rad/s^2, rad/s",
              "switching gains phi per channel (need phi_i > |d_i|)", 0.0, 1.0e4, low_open=True, length=3),
    ParamSpec("observer.eps", "double", 0.01, "rad", "boundary layer of tanh(s/eps)", 0.0, 10.0, low_open=True),
    ParamSpec("observer.form", "string", "standard", "",
              "standard: z_dot = A0 x + B0 u - ups; paper: z_dot = B0 u - ups", choices=FORMS),
    ParamSpec("observer.switching", "string", "tanh", "", "tanh (smooth) or sign (chatters)", choices=SWITCHINGS),
)

INDI_SPECS = (
    ParamSpec("indi.filter_tau_s", "double", 0.0, "s",
              "indi laws: time constant of the first-order filter applied to both the measured qdot and the"
              " previous command (synchronised); 0 = no filter", 0.0, 10.0),
    ParamSpec("indi.u_source", "string", "flown", "",
              "indi laws, the previous input of the increment: flown (the elevator the plant reports it flew, an"
              " actuator position sensor), model (the law's model of the actuator, model.actuator, run on its"
              " commands), command (its own last command: winds up when the elevator saturates)",
              choices=("flown", "model", "command")),
)

#: What the laws assume of the actuator: the observer integrates its model with the elevator
#: this model says is flown; INDI can take its previous input from it (indi.u_source: model).
MODEL_SPECS = (
    ParamSpec("model.actuator", "string", "plant", "",
              "the actuator the laws assume: plant (the plant's elevator_* values, which one parameter file sets"
              " for every node), custom (the model.elevator_* values below: a deliberate mismatch), none (the"
              " command is what is flown)", choices=("plant", "custom", "none")),
    ParamSpec("model.elevator_limit_deg", "double", 0.0, "deg", "model.actuator custom: deflection limit (0: off)",
              0.0, 90.0),
    ParamSpec("model.elevator_rate_limit_deg_s", "double", 0.0, "deg/s", "model.actuator custom: rate limit (0: off)",
              0.0, 1.0e5),
    ParamSpec("model.elevator_delay_steps", "integer", 0, "control periods", "model.actuator custom: transport delay",
              0, 1000, read_only=True),
    ParamSpec("model.elevator_bandwidth_rad_s", "double", 0.0, "rad/s",
              "model.actuator custom: servo natural frequency (0: ideal)", 0.0, 1.0e4),
    ParamSpec("model.elevator_damping", "double", 0.7, "", "model.actuator custom: servo damping ratio",
              0.0, 10.0, low_open=True),
)

#: The controller node only: what to do when the observer falls silent.
CONTROLLER_NODE_SPECS = (
    ParamSpec("controller.estimate_timeout_s", "double", 1.0, "s",
              "lockstep: wall time without the step's estimate before the controller flies on without the"
              " observer (hybrid -> adaptive, indi_observer -> indi)", 0.0, 3600.0, low_open=True),
    ParamSpec("controller.estimate_stale_steps", "integer", 50, "steps",
              "realtime: an estimate older than this many steps counts as lost (same fallback)", 1, 10 ** 9),
)

METRIC_SPECS = (
    ParamSpec("metrics.band_pct", "double", 2.0, "%", "settling band in % of the step", 0.0, 100.0, low_open=True),
    ParamSpec("metrics.ess_window_s", "double", 2.0, "s", "steady-state error = max |e| over this final window",
              0.0, 1.0e6, low_open=True),
    ParamSpec("metrics.channels", "string_array", ("theta",), "", "channels the Table-3 summary takes max/min over",
              choices=("theta", "alpha", "q", "mu")),
)

CONTROL_SPECS = REFERENCE_SPECS + LAW_SPECS + OBSERVER_SPECS + INDI_SPECS + MODEL_SPECS
SCHEMA = Schema.of(PLANT_SPECS, CONTROL_SPECS, CONTROLLER_NODE_SPECS, METRIC_SPECS)

#: The loop's nodes, in the order their values win where several declare a parameter (the
#: plant's vehicle is the truth; the controller's and observer's are their models of it).
LOOP_NODES = ("plant", "controller", "observer", "disturbance_injector")
RECORDER_SPECS = (
    ParamSpec("recorder.bag_dir", "string", "", "", "bag directory to create (empty: bags/<date-time>)",
              read_only=True),
    ParamSpec("recorder.storage", "string", "mcap", "", "rosbag2 storage plugin", choices=("mcap", "sqlite3"),
              read_only=True),
    ParamSpec("recorder.nodes", "string_array", LOOP_NODES, "",
              "the flight's nodes (in this namespace) whose parameters describe the flight", read_only=True),
    ParamSpec("recorder.describe_timeout_s", "double", 10.0, "s",
              "how long to wait for a node's parameters (its services, then its answers; unanswered requests are"
              " sent again every second) before recording it as missing, counted from when the plant's, the"
              " injector's and the controller's topics have publishers",
              0.0, 3600.0, low_open=True),
    ParamSpec("recorder.after_flight", "string", "exit", "",
              "when the plant reports the flight done: close the bag and exit, or close it and record the"
              " next flight (its first state) into <bag_dir>-2, -3, ...", choices=("exit", "next")),
)
#: Every parameter a node of the package declares: what one parameters file shared by every node
#: (``/**:``) may hold. A node refuses a name outside it (a typo rclpy would silently ignore).
NODE_PARAMETERS = Schema.of(SCHEMA, RECORDER_SPECS)
