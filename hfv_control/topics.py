"""The whole topic contract: the plant side's topics (:mod:`hfv_plant.topics`, re-exported here),
the control side's own (the adaptation), and the sets of a flight's topics.

The control side's nodes, the runner's collector, the recorder, the player and the bag reader take
every topic from here. Pure (no rclpy).
"""
from __future__ import annotations

from hfv_plant import topics as _plant
from hfv_plant.topics import *  # noqa: F401,F403 (the plant side's contract, whole: its __all__)
from hfv_plant.topics import (APPLIED, CLOCK, COMMAND, DIAGNOSTICS, DISTURBANCE, DONE, ELEVATOR_CMD, ESTIMATE,
                              JOINT_STATE, LOOP_PUB, OUTPUTS_TOPIC, PARAMETER_EVENTS, READY, REFERENCE, STATE,
                              STATE_TRUE, Layout, Topic)

#: hfv/adaptation: the MRAC gains and reference model the step's command was computed with.
ADAPTATION = Layout(("theta1_alpha", "theta1_q", "theta1_theta", "theta2", "xm_alpha", "xm_q", "xm_theta"))
ADAPTATION_TOPIC = Topic("hfv/adaptation", JOINT_STATE, LOOP_PUB,
                         "Theta1, Theta2 and xm of step k, one named position each", ADAPTATION)

#: The topics of one step of the loop, each published once a step.
LOOP = (STATE, OUTPUTS_TOPIC, DISTURBANCE, ESTIMATE, ELEVATOR_CMD, ADAPTATION_TOPIC)
#: What a bag of a flight holds: the loop, the truth (with the sensor models on), the command
#: override and the command in force, the end-of-flight report, the live retunes (as they were
#: made, and as the nodes applied them).
RECORDED = LOOP + (STATE_TRUE, REFERENCE, COMMAND, DONE, PARAMETER_EVENTS, APPLIED)
#: Every topic of the contract by name.
BY_NAME = {t.name: t for t in RECORDED + (READY, CLOCK, DIAGNOSTICS)}

__all__ = [*_plant.__all__, "ADAPTATION", "ADAPTATION_TOPIC", "LOOP", "RECORDED", "BY_NAME"]
