"""The topic contract: every topic's name, message type, QoS and field layout, defined once.

This module holds the topics the plant side knows (what the plant and the injector publish and
read, and what every node announces); the control side's own (the adaptation) and the sets of a
flight's topics are :mod:`hfv_control.topics`, which gives the whole contract. Every node, the
runner's collector, the recorder, the player and the bag reader use these definitions; nothing
else spells a topic name or indexes a message by position. This module is pure (no rclpy): the
bag tools use it without ROS, and :mod:`hfv_ros.messages` binds it to rclpy's message classes
and QoS profiles.

Names. Loop topics are relative, so a namespace or a remap runs two vehicles side by side;
``/clock`` and ``/diagnostics`` are absolute, as ROS tools expect, and ``/parameter_events``
is rclpy's own.

Time is integer nanoseconds: every loop message carries ``header.stamp = t_k`` (simulation
time), and nodes match steps on those integers (``k * 1e-3`` as a float differs from
``k * h_ns * 1e-9`` in the last bit for a quarter of the steps).

Layouts. Signals with no standard message of their own (the measured outputs, the
adaptation) are ``sensor_msgs/JointState`` with one named ``position`` per signal
(:class:`Layout`): stamped, and labelled, so ``ros2 topic echo``, PlotJuggler and Foxglove
show each by its name.

Decoding. The loop's subscriptions are raw: rclpy building a message object costs about as
much as everything else a delivery costs, and a node needs only the stamp and a few doubles.
:func:`decode_vector3_stamped` and :func:`decode_joint_state` read little-endian CDR (what
every RMW here sends) directly and hand anything else to the rosbags typestore;
``bench/ros_loop.py`` measures this path against rclpy's (``decode.using``) in one run,
and the tests use rclpy's serializer as the oracle.

Encoding. The loop's publishers hand rclpy serialized bytes (its raw path), written by
:class:`Writer` for a topic's fixed layout: one ``struct`` call a message instead of rclpy
converting a message object and serializing it (26 against 44 us for a JointState here).
rclpy's deserializer and the rosbags typestore read them back to the same message (tested).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from hfv_plant.model import OUTPUT_LABELS


#: The contract (what hfv_control.topics re-exports with the control side's own)
__all__ = [
    'Qos', 'LOOP_PUB', 'LOOP_SUB', 'RECORD_SUB', 'LATCHED_PUB', 'LATCHED_SUB', 'DIAGNOSTICS_QOS',
    'PARAMETER_EVENTS_QOS', 'Layout', 'OUTPUTS', 'ELEVATOR', 'Topic', 'VECTOR3_STAMPED', 'JOINT_STATE', 'STRING',
    'STATE', 'STATE_TRUE', 'DISTURBANCE', 'ESTIMATE', 'ELEVATOR_CMD', 'ABSURD_ELEVATOR_RAD', 'OUTPUTS_TOPIC',
    'REFERENCE', 'COMMAND', 'READY', 'DONE', 'CLOCK', 'DIAGNOSTICS', 'PARAMETER_EVENTS', 'APPLIED', 'absolute',
    'stamp_ns', 'seconds_to_ns', 'decode', 'decode_vector3_stamped', 'decode_joint_state', 'decode_many',
    'Writer', 'header_stamp_ns'
]


@dataclass(frozen=True)
class Qos:
    """A QoS profile as data: reliable always (a lost loop message stalls lockstep for good)."""

    depth: int | None  # None: keep all
    latched: bool = False  # transient local (late joiners get the last samples) or volatile


#: What the loop's publishers offer: volatile, so a subscriber that joins mid-flight sees current
#: data (``ros2 topic echo --once`` a current sample); deep only so that a reader that falls
#: behind (a collector or recorder in a starved process) is still repaired by retransmission.
#: A reader that must not miss the start (collector, recorder) joins the ``ready`` handshake.
LOOP_PUB = Qos(5000)
#: The loop nodes' own readers: one message in flight per topic, some slack for early arrivals.
LOOP_SUB = Qos(100)
#: Readers that must never lose a message, even when they fall behind (collector, recorder).
RECORD_SUB = Qos(None)
#: Announcements (ready, done, the command in force): late joiners still get the last one.
LATCHED_PUB = Qos(1, latched=True)
#: Listening to announcements from many publishers: a depth-1 reader would keep only the
#: newest of several that arrive together.
LATCHED_SUB = Qos(100, latched=True)
#: /diagnostics, as diagnostic_updater publishes it.
DIAGNOSTICS_QOS = Qos(10)
#: /parameter_events, as rclpy publishes it.
PARAMETER_EVENTS_QOS = Qos(1000)


@dataclass(frozen=True)
class Layout:
    """Named positions of a labelled ``JointState``: ``name[i]`` labels ``position[i]``."""

    labels: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.labels)

    def index(self, label: str) -> int:
        return self.labels.index(label)


#: hfv/outputs: what the plant measures at t_k (the rates with the inputs held over the last
#: period), then the elevator it flew over that period (after its actuator) and the stamp, in
#: seconds, of the command that elevator came from (-1: none yet). A controller that joins a
#: run uses that stamp to know its own commands are being flown.
OUTPUTS = Layout(OUTPUT_LABELS + ("elevator_applied", "elevator_cmd_stamp_s"))
#: hfv/elevator_cmd: one joint.
ELEVATOR = Layout(("elevator",))


@dataclass(frozen=True)
class Topic:
    """One topic: its name (relative unless it starts with '/'), type, publisher QoS, content."""

    name: str
    type_name: str  # pkg/msg/Name, as rosbag2 and the rosbags typestore spell it
    qos: Qos
    content: str
    layout: Layout | None = None


VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"

STATE = Topic("hfv/state", VECTOR3_STAMPED, LOOP_PUB,
              "the state x_k as the sensors give it (what the controller and observer see): x = alpha (rad),"
              " y = q (rad/s), z = theta (rad)")
STATE_TRUE = Topic("hfv/state_true", VECTOR3_STAMPED, LOOP_PUB,
                   "the true state x_k, published while the sensor models are on (else hfv/state is the truth);"
                   " what the metrics are taken on")
DISTURBANCE = Topic("hfv/disturbance", VECTOR3_STAMPED, LOOP_PUB, "the true disturbance d(t_k) (rad/s, rad/s^2, rad/s)")
ESTIMATE = Topic("hfv/disturbance_estimate", VECTOR3_STAMPED, LOOP_PUB, "the observer's estimate dhat_k")
ELEVATOR_CMD = Topic("hfv/elevator_cmd", JOINT_STATE, LOOP_PUB, "u_k (rad): joint 'elevator', position", ELEVATOR)
#: A command beyond this (pi/2) is not an elevator deflection but a fault: the plant rejects it and
#: holds the last good one, and the observer, modelling the elevator flown, does the same.
ABSURD_ELEVATOR_RAD = 1.5707963267948966
OUTPUTS_TOPIC = Topic("hfv/outputs", JOINT_STATE, LOOP_PUB,
                      "outputs at t_k of the true state (qdot as its sensor gives it) and the elevator flown, one"
                      " named position each", OUTPUTS)
REFERENCE = Topic("hfv/reference", VECTOR3_STAMPED, LOOP_PUB,
                  "optional command override: x = alpha_c, y = q_c, z = theta_c (rad)")
COMMAND = Topic("hfv/command", VECTOR3_STAMPED, LATCHED_PUB,
                "the command the controller tracks from the step in the stamp on (latched, on change)")
READY = Topic("hfv/ready", STRING, LATCHED_PUB,
              "'<node> reads <topic> ...' once a node's endpoints have matched; the plant's, as its flight"
              " starts, adds 'waits <node> ...' (latched)")
DONE = Topic("hfv/done", STRING, LATCHED_PUB, "the plant's end-of-flight report, JSON (latched)")
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", LOOP_PUB, "simulation time t_k, for use_sim_time nodes")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS,
                    "every node's health, once a second")
PARAMETER_EVENTS = Topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent", PARAMETER_EVENTS_QOS,
                         "rclpy's parameter changes: live retunes")

APPLIED = Topic("hfv/applied", "rcl_interfaces/msg/ParameterEvent", Qos(100),
                "the parameters a node has applied, as the values they took, stamped with the step from which"
                " they act (a set takes effect at the node's next step; /parameter_events says when it was made)")
def absolute(name: str, namespace: str = "/") -> str:
    """``name`` resolved in ``namespace`` (what rosbag2 records), e.g. ``/veh1/hfv/state``."""
    if name.startswith("/"):
        return name
    return namespace.rstrip("/") + "/" + name


# --- time ---------------------------------------------------------------------------------------

def stamp_ns(stamp) -> int:
    """``builtin_interfaces/Time`` (rclpy's or rosbags') -> integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def seconds_to_ns(s: float) -> int:
    """A time carried as float seconds in a layout (exact below 104 days) -> ns."""
    return int(round(s * 1e9))


# --- decoding -----------------------------------------------------------------------------------

class decode:  # noqa: N801 - a namespace for the switch below
    """``decode.using = f`` (``f(bytes, type name) -> message``) routes every message through
    ``f`` instead of the CDR reader: the bench compares rclpy's deserializer this way."""

    using = None


_CDR_LE = b"\x00\x01"


def _align(r: int, n: int) -> int:
    return (r + n - 1) // n * n


def _cdr_header(b: bytes) -> tuple[int, int]:
    """``(stamp ns, offset after frame_id)`` of a message that starts with a std_msgs/Header.
    Offsets are relative to the data after the 4-byte encapsulation header, to which CDR aligns."""
    sec, nsec, slen = struct.unpack_from("<iII", b, 4)
    return sec * 1_000_000_000 + nsec, 12 + slen


def _deserialize(b: bytes, type_name: str):
    if decode.using is not None:
        return decode.using(b, type_name)
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(bytes(b), type_name)


def decode_vector3_stamped(b: bytes) -> tuple[int, tuple[float, float, float]]:
    """geometry_msgs/Vector3Stamped bytes -> ``(stamp ns, (x, y, z))``."""
    if decode.using is not None or b[:2] != _CDR_LE:
        m = _deserialize(b, VECTOR3_STAMPED)
        return stamp_ns(m.header.stamp), (m.vector.x, m.vector.y, m.vector.z)
    ns, r = _cdr_header(b)
    return ns, struct.unpack_from("<3d", b, 4 + _align(r, 8))


#: JointState layouts seen, by the offset of their names: (the names and the position count as
#: serialized, the offset of the positions, their struct format). A loop topic has one layout, so
#: its messages skip parsing the names (7 strings for hfv/outputs) after the first.
_JOINT_LAYOUTS: dict[int, list[tuple[bytes, int, str]]] = {}


def decode_joint_state(b: bytes) -> tuple[int, tuple[float, ...]]:
    """sensor_msgs/JointState bytes -> ``(stamp ns, position)``."""
    if decode.using is not None or b[:2] != _CDR_LE:
        m = _deserialize(b, JOINT_STATE)
        return stamp_ns(m.header.stamp), tuple(float(v) for v in m.position)
    ns, r = _cdr_header(b)
    r = _align(r, 4)
    known = _JOINT_LAYOUTS.get(r, ())
    if type(b) is bytes:
        for names, at, fmt in known:
            if b.startswith(names, 4 + r):
                return ns, struct.unpack_from(fmt, b, at)
    counted, at, npos = _positions(b, r)
    if type(b) is bytes and len(known) < 8:  # padding is not specified: bound what odd writers add
        _JOINT_LAYOUTS.setdefault(r, []).append((bytes(b[4 + r:4 + counted]), at, f"<{npos}d"))
    return ns, struct.unpack_from(f"<{npos}d", b, at)


def _positions(b: bytes, r: int) -> tuple[int, int, int]:
    """Where a JointState's positions are, its names starting at offset ``r`` (after the header,
    aligned): ``(the offset just after the position count, the offset of the first position in
    ``b``, how many)``; offsets relative to the data after the encapsulation header but the
    second, which is absolute."""
    (names,) = struct.unpack_from("<I", b, 4 + r)
    r += 4
    for _ in range(names):
        r = _align(r, 4)
        (slen,) = struct.unpack_from("<I", b, 4 + r)
        r += 4 + slen
    r = _align(r, 4)
    (npos,) = struct.unpack_from("<I", b, 4 + r)
    counted = r + 4
    return counted, 4 + (_align(counted, 8) if npos else counted), npos


def _values_at(b: bytes, type_name: str) -> tuple[int, int] | None:
    """``(offset of the doubles, how many)`` of one message of a loop type in little-endian CDR,
    or None (another byte order: left to the typestore)."""
    if b[:2] != _CDR_LE:
        return None
    ns, r = _cdr_header(b)
    if type_name == VECTOR3_STAMPED:
        return 4 + _align(r, 8), 3
    _, at, npos = _positions(b, _align(r, 4))
    return at, npos


def decode_many(messages: list, type_name: str) -> tuple[np.ndarray, list[tuple[float, ...]] | np.ndarray]:
    """Many messages of one loop topic at once: ``(stamps ns (m,), values)``, in order. Messages of
    one publisher's fixed layout (the same length and the same bytes but for the stamp: what this
    package's writers send) are read with one numpy call; the values are then an (m, count) array.
    Any other mix is read one message at a time (a list of tuples), as :func:`decode_vector3_stamped`
    and :func:`decode_joint_state` read them."""
    one = decode_vector3_stamped if type_name == VECTOR3_STAMPED else decode_joint_state
    if not messages:
        return np.empty(0, dtype=np.int64), np.empty((0, 0))
    first = bytes(messages[0])
    at = _values_at(first, type_name) if decode.using is None else None
    size = len(first)
    if at is not None and all(len(m) == size for m in messages):
        raw = np.frombuffer(b"".join(messages), dtype=np.uint8).reshape(len(messages), size)
        off, count = at
        if (raw[:, 12:off] == raw[0, 12:off]).all() and off + 8 * count <= size:
            sec = raw[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
            nsec = raw[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
            values = raw[:, off:off + 8 * count].copy().view("<f8")
            return sec * 1_000_000_000 + nsec, values
    decoded = [one(m) for m in messages]
    return np.array([d[0] for d in decoded], dtype=np.int64), [d[1] for d in decoded]


# --- encoding -----------------------------------------------------------------------------------

class Writer:
    """Little-endian CDR bytes of one topic's messages, whose layout is fixed (``frame_id`` empty;
    a JointState's names from its :class:`Layout`, no velocity or effort): :meth:`encode` fills
    in the stamp and the values."""

    def __init__(self, topic: Topic):
        data = bytearray(b"\x01\x00\x00\x00\x00")  # (stamp: 8 bytes, written per message) frame_id ''

        def align(n: int) -> None:
            data.extend(b"\x00" * (-(len(data) + 8) % n))  # offsets count from the stamp

        if topic.type_name == VECTOR3_STAMPED:
            self.count = 3
        elif topic.type_name == JOINT_STATE and topic.layout is not None and len(topic.layout):
            self.count = len(topic.layout)
            align(4)
            data.extend(struct.pack("<I", self.count))
            for label in topic.layout.labels:
                align(4)
                raw = label.encode() + b"\x00"
                data.extend(struct.pack("<I", len(raw)) + raw)
            align(4)
            data.extend(struct.pack("<I", self.count))
        else:
            raise ValueError(f"no writer for {topic.name} ({topic.type_name})")
        align(8)
        tail = struct.pack("<II", 0, 0) if topic.type_name == JOINT_STATE else b""  # velocity, effort
        self._struct = struct.Struct(f"<4siI{len(data)}s{self.count}d{len(tail)}s")
        self._mid, self._tail = bytes(data), tail

    def encode(self, ns: int, values) -> bytes:
        sec, nsec = divmod(ns, 1_000_000_000)
        return self._struct.pack(_CDR_LE + b"\x00\x00", sec, nsec, self._mid, *values, self._tail)


def header_stamp_ns(b: bytes | memoryview) -> int:
    """The ``header.stamp`` of any serialized stamped message (CDR, either byte order)."""
    fmt = "<iI" if b[1] == 1 else ">iI"
    sec, nsec = struct.unpack_from(fmt, b, 4)
    return sec * 1_000_000_000 + nsec
