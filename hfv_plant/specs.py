"""Parameters of the plant side: vehicle, aerodynamics, uncertainty, run timing."""
from __future__ import annotations

from hfv_plant.disturbance import DISTURBANCE_SPECS
from hfv_plant.model import AERO_SPECS, VEHICLE_SPECS
from hfv_plant.schema import ParamSpec
from hfv_plant.sensors import SENSOR_SPECS

UNCERTAINTY_SPECS = (
    ParamSpec("delta_iy", "double", 0.2, "", "inertia uncertainty: Iy = Iy0 (1 + delta_iy (2r - 1)), r ~ U(0,1)"
              " from seed", 0.0, 0.9),
    ParamSpec("iy_ratio", "double", 0.0, "", "the truth's inertia Iy/Iy0, fixed: 0.1 to 10 (0: drawn from seed with"
              " delta_iy, whose largest 0.9 gives 0.1 to 1.9)", 0.0, 10.0),
    ParamSpec("delta_mu_deg", "double", 2.0, "deg", "modelling error: true track inclination mu* = mu_ide + delta_mu",
              -5.0, 5.0),
    ParamSpec("seed", "integer", 0, "", "seed of the run's random draws: the inertia, and the key of the sensor noise",
              0, 2 ** 63 - 1),
)

RUN_SPECS = (
    ParamSpec("control_rate_hz", "double", 1000.0, "Hz",
              "control (and lockstep) rate; the period is rounded to whole ns", 1.0, 1.0e5, read_only=True),
    ParamSpec("physics_substeps", "integer", 2, "", "RK4 substeps per control period", 1, 1000, read_only=True),
    ParamSpec("duration_s", "double", 20.0, "s", "simulated flight time", 0.0, 1.0e6, low_open=True),
    ParamSpec("x0", "double_array", (0.0, 0.0, 0.0), "rad, rad/s, rad", "initial state [alpha, q, theta]",
              -1.0, 1.0, length=3),
)

#: The control rate alone (the controller and observer step at it; the plant owns the rest of RUN_SPECS).
RATE_SPECS = tuple(s for s in RUN_SPECS if s.name == "control_rate_hz")

#: Every node: how the loop runs.
LOOP_SPECS = (
    ParamSpec("mode", "string", "lockstep", "",
              "lockstep: the plant waits for every input of a step; realtime: wall-clock steps, inputs held",
              choices=("lockstep", "realtime"), read_only=True),
    ParamSpec("step_timeout_s", "double", 5.0, "s",
              "wall time an input may be late (lockstep) or silent (realtime) before it is reported",
              0.0, 3600.0, low_open=True),
)

#: The elevator actuator (hfv_plant.actuator): the plant flies it; the observer and the
#: controller declare it too, as the actuator their laws assume by default (model.actuator: plant).
ACTUATOR_SPECS = (
    ParamSpec("elevator_limit_deg", "double", 0.0, "deg",
              "elevator deflection limit |u| (0: off)", 0.0, 90.0),
    ParamSpec("elevator_rate_limit_deg_s", "double", 0.0, "deg/s",
              "elevator rate limit (0: off)", 0.0, 1.0e5),
    ParamSpec("elevator_delay_steps", "integer", 0, "control periods",
              "transport delay of the command: u_k is flown from step k + n (read-only: changing it"
              " mid-flight would drop or repeat commands in the delay line)", 0, 1000, read_only=True),
    ParamSpec("elevator_bandwidth_rad_s", "double", 0.0, "rad/s",
              "natural frequency of the second-order servo (0: ideal, the command itself)", 0.0, 1.0e4),
    ParamSpec("elevator_damping", "double", 0.7, "", "damping ratio of the servo", 0.0, 10.0, low_open=True),
)

#: The plant's realtime loop (hfv_ros.pacing): its pace, its scheduling, and what a flight
#: must meet to be a realtime flight (else it ends ``realtime_missed``, exit 1, and is not scored).
REALTIME_SPECS = (
    ParamSpec("realtime.speed", "double", 1.0, "", "realtime: the real-time factor, simulated seconds per wall second"
              " (as PX4's speed factor and ArduPilot's SIM_SPEEDUP): 0.1 steps every period / 0.1 of wall time, for a"
              " machine that cannot keep the rate", 0.01, 10.0, read_only=True),
    ParamSpec("realtime.min_rate_pct", "double", 99.0, "%", "realtime: a flight whose achieved rate is below this share"
              " of control_rate_hz x realtime.speed is not a realtime flight", 0.0, 100.0),
    ParamSpec("realtime.max_late_pct", "double", 0.1, "%", "realtime: nor one with more than this share of its steps"
              " flown with a late input (a command or disturbance older than the state it answers)", 0.0, 100.0),
    ParamSpec("realtime.max_overrun_ms", "double", 5.0, "ms",
              "realtime: nor one with a tick later than this (wall time)", 0.0, 1.0e6),
    ParamSpec("realtime.priority", "integer", 10, "", "realtime: SCHED_FIFO priority of the plant's stepping thread"
              " where the process may use it (0: ordinary scheduling)", 0, 99, read_only=True),
    ParamSpec("realtime.cpu", "integer", -1, "", "realtime: the CPU the stepping thread is pinned to (-1: the last one"
              " the process may use)", -1, 4095, read_only=True),
)

#: The plant node only.
PLANT_NODE_SPECS = REALTIME_SPECS + (
    ParamSpec("scenario", "string", "paper_harsh", "",
              "name of the scenario flown (config/<scenario>.yaml sets it): the label of the flight's bags and scores",
              read_only=True),
    ParamSpec("publish_clock", "bool", True, "",
              "publish /clock (simulation time); one plant per ROS graph may: turn it off on the others "
              "(read-only: the /clock publisher is made, or not, at start, and the clash check follows it)",
              read_only=True),
    ParamSpec("lockstep.on_timeout", "string", "end", "",
              "when an input is later than step_timeout_s: end the run, or hold the last value and go on",
              choices=("end", "hold")),
    ParamSpec("lockstep.wait_for", "string_array", ("controller", "disturbance_injector"), "",
              "nodes whose 'ready' announcement the plant waits for before the first step"),
    ParamSpec("autostart", "bool", True, "", "start the flight as soon as every awaited node is ready"),
)

PLANT_SPECS = (VEHICLE_SPECS + AERO_SPECS + UNCERTAINTY_SPECS + RUN_SPECS + DISTURBANCE_SPECS + LOOP_SPECS
               + ACTUATOR_SPECS + SENSOR_SPECS + PLANT_NODE_SPECS)
