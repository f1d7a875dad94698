"""Lockstep runs through the four nodes equal the offline core.

The offline reference is ``simulator.simulate``; "equal" is 1e-9 rad on the
state, command and disturbance-estimate series (docs/design.md section 3: the nodes call
the same core functions in the same order, time is integer nanoseconds).
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from hfv_control.ros import runner
from hfv_control.sim.offline import simulate
from hfv_plant.plant import step_count

from rosutil import ATOL_RAD, assert_same_flight, harsh, node_loop


def test_in_process_full_harsh_hybrid_run_equals_the_offline_core(ros_domain):
    """20 s of paper_harsh with the hybrid law, 20,001 states, in one process."""
    p = harsh(20.0)
    ref = simulate(p)
    ros = runner.run_in_process(p, timeout_s=240)
    assert ros.x.shape == (20001, 3)
    assert_same_flight(ros, ref)
    np.testing.assert_allclose(ros.d, ref.d, rtol=0, atol=ATOL_RAD, err_msg="series d")
    # The nodes' own arithmetic (one plant, PlantStepper, d(t) per step) reproduced bit for bit:
    # anything else would mean a message was matched to the wrong step somewhere.
    same = node_loop(p)
    for name in ("x", "u", "dhat"):
        assert np.array_equal(getattr(ros, name), same[name]), f"{name} not bit-identical to the node loop"


def _multiprocess_equals_offline(duration_s: float) -> None:
    p = harsh(duration_s)
    ref = simulate(p)
    t0 = time.monotonic()
    ros = runner.run_multiprocess(p, timeout_s=60 + 10 * duration_s)
    wall = time.monotonic() - t0
    n = step_count(p)
    assert ros.x.shape == (n + 1, 3)
    assert_same_flight(ros, ref)
    same = node_loop(p)
    for name in ("x", "u", "dhat"):
        assert np.array_equal(getattr(ros, name), same[name]), f"{name} not bit-identical to the node loop"
    print(f"multiprocess: {n} steps in {wall:.1f} s wall, start-up included")


def test_multiprocess_harsh_hybrid_run_equals_the_offline_core(ros_domain):
    """The same through four node processes (their installed executables), 5 s of flight.

    Not the full 20 s here: across processes the loop makes ~600-900 steps/s on
    this shared 2-core machine, and a full 20 s flight took 35.5 s wall (load
    average 3.7), a fifth of the suite's budget; 5 s (5,001 states) takes ~12 s.
    The lockstep logic is the same at every step; the full flight is the soak
    test below (``make soak``).
    """
    _multiprocess_equals_offline(5.0)


@pytest.mark.soak
def test_multiprocess_full_harsh_hybrid_run_equals_the_offline_core(ros_domain):
    """The full 20 s paper_harsh hybrid flight through four processes (~35 s wall here)."""
    _multiprocess_equals_offline(20.0)


def test_contract_decoders_match_rclpy_deserialisation():
    """The contract's CDR fast path decodes what rclpy would (odd string lengths included),
    and its fallback (the rosbags typestore) decodes big-endian CDR to the same values."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState

    from hfv_control import topics as T

    ts = get_typestore(Stores.ROS2_JAZZY)
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]

    def big_endian(type_name, stamp, frame, **fields):
        """The same message serialised big-endian by the rosbags typestore (no RMW here sends that)."""
        msg = ts.types[type_name](header=Header(stamp=Time(sec=stamp[0], nanosec=stamp[1]), frame_id=frame), **fields)
        return ts.serialize_cdr(msg, type_name, little_endian=False)

    rng = np.random.default_rng(1)
    for frame in ("", "a", "base_link", "abcdefg"):
        v = Vector3Stamped()
        v.header.stamp.sec, v.header.stamp.nanosec, v.header.frame_id = 7, 123456789, frame
        v.vector.x, v.vector.y, v.vector.z = rng.normal(size=3).tolist()
        raw = serialize_message(v)
        assert T.decode_vector3_stamped(raw) == (7_123_456_789, (v.vector.x, v.vector.y, v.vector.z))
        big = big_endian(T.VECTOR3_STAMPED, (7, 123456789), frame,
                         vector=ts.types["geometry_msgs/msg/Vector3"](x=v.vector.x, y=v.vector.y, z=v.vector.z))
        assert big[:2] != raw[:2] and T.decode_vector3_stamped(big) == T.decode_vector3_stamped(raw)
        for names, pos in (([], []), (["elevator"], [0.25]), (["a", "bcd", "efghij"], [1.0, -2.0, 3.5])):
            j = JointState(name=names, position=pos, velocity=[9.0] * len(pos))
            j.header.stamp.sec, j.header.stamp.nanosec, j.header.frame_id = 1, 5, frame
            raw = serialize_message(j)
            assert T.decode_joint_state(raw) == (1_000_000_005, tuple(pos))
            assert T.decode_joint_state(raw) == (1_000_000_005, tuple(pos))  # the layout seen before
            big = big_endian(T.JOINT_STATE, (1, 5), frame, name=names, position=np.array(pos, float),
                             velocity=np.full(len(pos), 9.0), effort=np.zeros(0))
            assert T.decode_joint_state(big) == (1_000_000_005, tuple(pos))
            assert T.header_stamp_ns(big) == T.header_stamp_ns(raw) == 1_000_000_005
        # same offsets, other names or another count: never read with a layout seen before
        for names, pos in ((["x", "bcd", "efghij"], [4.0, 5.0, 6.0]), (["a", "bcd", "efghij", "k"], [1.0] * 4),
                           (["a", "bcd", "efghij"], [7.0, 8.0])):
            j = JointState(name=names, position=pos)
            j.header.stamp.sec, j.header.frame_id = 2, frame
            assert T.decode_joint_state(serialize_message(j)) == (2_000_000_000, tuple(pos))


def test_contract_writers_give_what_rclpy_and_rosbags_read():
    """The loop's messages go out as bytes from the contract's writer: rclpy's deserializer (the
    oracle), the rosbags typestore (the bag tools) and the contract's reader all read back the
    stamp, an empty frame_id, the layout's names and the values, bit for bit. (rclpy's own
    serializer leaves its alignment padding uninitialised, so its bytes are not compared.)"""
    from rclpy.serialization import deserialize_message
    from rosbags.typesys import Stores, get_typestore

    from hfv_control import topics as T
    from hfv_ros.messages import TYPES

    ts = get_typestore(Stores.ROS2_JAZZY)
    rng = np.random.default_rng(11)
    for topic in (*T.LOOP, T.STATE_TRUE):
        w = T.Writer(topic)
        for ns in (0, 1_000_000, 12_345_678_901):
            values = rng.normal(size=w.count).tolist()
            values[0] = -0.0 if ns == 0 else values[0]
            raw = w.encode(ns, values)
            m = deserialize_message(raw, TYPES[topic.type_name])
            b = ts.deserialize_cdr(raw, topic.type_name)
            for msg in (m, b):
                assert T.stamp_ns(msg.header.stamp) == ns and msg.header.frame_id == ""
            if topic.type_name == T.VECTOR3_STAMPED:
                got = [(msg.vector.x, msg.vector.y, msg.vector.z) for msg in (m, b)]
                assert T.decode_vector3_stamped(raw) == (ns, tuple(values))
            else:
                assert list(m.name) == list(b.name) == list(topic.layout.labels)
                assert len(m.velocity) == len(m.effort) == len(b.velocity) == len(b.effort) == 0
                got = [tuple(m.position), tuple(b.position)]
                assert T.decode_joint_state(raw) == (ns, tuple(values))
            for g in got:
                assert np.array_equal(np.array(g).view(np.uint64), np.array(values).view(np.uint64)), topic.name
    with pytest.raises(ValueError, match="no writer for hfv/done"):
        T.Writer(T.DONE)


@pytest.mark.parametrize("law", ["hybrid", "indi_observer"])
def test_elevator_limits_fly_the_same_through_the_nodes_as_offline(ros_domain, law):
    """Deflection and rate limits in the plant node equal the offline actuator, bit for bit; the
    incremental law takes the flown elevator from hfv/outputs, offline from the same actuator."""
    p = harsh(2.0, law=law, elevator_limit_deg=0.1, elevator_rate_limit_deg_s=1.0)
    ref = simulate(p)
    ros = runner.run_in_process(p, timeout_s=120)
    assert np.sum(ref.u_applied[:-1] != ref.u[:-1]) > 100, "the limits must bite in this test"
    for name in ("x", "u", "dhat", "u_applied"):
        np.testing.assert_array_equal(getattr(ros, name), getattr(ref, name), err_msg=name)
    # outputs: offline evaluates them for the whole run at once (rounding differs in the last bits)
    np.testing.assert_allclose(ros.y, ref.y, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("law", ["hybrid", "indi_observer"])
def test_lockstep_equals_offline_bit_for_bit_with_every_actuator_and_sensor_model_on(ros_domain, law):
    """Delay, servo and limits on the elevator; noise, bias and delay on the sensors and on qdot:
    the nodes fly the offline numbers exactly (the noise is addressed by seed, step and channel),
    the adaptive law's hedged reference model and leaky gains included."""
    p = harsh(1.0, law=law, seed=3, elevator_limit_deg=5.0, elevator_rate_limit_deg_s=200.0, elevator_delay_steps=2,
              elevator_bandwidth_rad_s=150.0, **{"sensor.noise_std": [1e-4, 2e-4, 1e-4],
                                                  "sensor.bias": [1e-4, 0.0, -1e-4], "sensor.delay_steps": 1,
                                                  "sensor.qdot_noise_std": 0.01, "sensor.qdot_delay_steps": 1,
                                                  "adaptive.sigma": 5.0, "adaptive.emod": 0.5})
    ref = simulate(p)
    ros = runner.run_in_process(p, timeout_s=120)
    assert not np.array_equal(ref.x_meas, ref.x), "the sensor models must be on in this test"
    names = ("x", "x_meas", "u", "dhat", "u_applied") + (("theta1", "theta2", "xm") if law == "hybrid" else ())
    for name in names:
        np.testing.assert_array_equal(getattr(ros, name), getattr(ref, name), err_msg=name)
