"""Disturbance injector: answers each state ``x_k`` with ``d(t_k)`` on ``hfv/disturbance``."""
from __future__ import annotations

from typing import Any, Mapping

from hfv_plant.disturbance import DISTURBANCE_SPECS, disturbance_from_params
from hfv_plant import topics as T
from hfv_ros import messages as M
from hfv_ros.params import ParamNode
from hfv_ros.spin import ReadyAnnouncer, ReadyBook, arrival, run_node, warm_in_background
from hfv_plant.specs import LOOP_SPECS

SPECS = DISTURBANCE_SPECS + LOOP_SPECS


class DisturbanceInjector(ParamNode):
    """Publishes the true disturbance d(t_k) for every step; profile, amplitudes, scale all live."""

    NODE_NAME = "disturbance_injector"
    SPECS = SPECS

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, SPECS, **kwargs)
        self.book = ReadyBook(self)
        self.pub = M.LoopPublisher(self, T.DISTURBANCE, gate=self.p["mode"] == "lockstep",
                                   expect=self.book.expected_readers)
        self.sub = M.subscription(self, T.STATE, self.on_state, T.LOOP_SUB, raw=True)
        self.profile = disturbance_from_params(self.p)
        self.joined = False
        self.warmed = warm_in_background(self, lambda: self.profile(0.0))  # the compiled d(t), before the first step
        self.ready = ReadyAnnouncer(self, lambda: self.sub.get_publisher_count() >= 1
                                    and self.pub.get_subscription_count() >= 1, warmed=self.warmed)

    def on_params_changed(self, old: Mapping[str, Any], changed: Mapping[str, Any]) -> None:
        self.profile = disturbance_from_params(self.p)
        self.get_logger().info(f"disturbance changed ({', '.join(changed)})")

    def on_state(self, raw: bytes) -> None:
        ns, _ = T.decode_vector3_stamped(raw)
        if arrival(self, ns, self.joined, self.warmed) == "backlog":  # d(t) needs no history to join
            return
        self.joined = True
        self.take_effect(ns)
        self.pub.send(ns, self.profile(ns * 1e-9))


def main(args=None, *, known=None) -> int:
    """``known``: every parameter name of the graph's nodes (the executable gives the package's)."""
    return run_node(DisturbanceInjector, args, known=known)
