"""rosbag2 bags of flights, written and read with the rosbags library (no rclpy here).

A flight's bag is a standard rosbag2 directory (MCAP by default, sqlite3 on request) holding
the topics of :data:`hfv_plant.topics.RECORDED` as the serialized bytes received, with log
time = the message's simulation stamp (the latched and event topics: the flight time the
recorder had reached when they arrived). What the flight was (scenario, law, seed and every
parameter of every node, as the nodes themselves reported them when the flight started)
is the bag's custom metadata, key :data:`RUN_KEY`, in ``metadata.yaml``; live retunes are the
recorded ``/parameter_events``; the plant's end-of-flight report is the recorded ``hfv/done``.
So a bag alone says how it was made, whether the flight reached its planned end, and
whether it was retuned on the way.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from hfv_plant import metrics
from hfv_plant import topics as T
from hfv_plant.topics import Topic
from hfv_control.sim.scenarios import changed_from_scenario

#: The custom-metadata key of the run description.
RUN_KEY = "hfv_control.run"
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
#: What rosbag2 on the machine the bags are for would write in ``ros_distro``.
ROS_DISTRO = "jazzy"

_TYPESTORE = None


def typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class BagError(Exception):
    """A path that is not a readable bag of a flight, or a bag that cannot be written."""


def rosbag2_qos(depth: int | None, *, reliable: bool = True, latched: bool = False) -> Qos:
    """A QoS profile as rosbag2 records it in ``offered_qos_profiles``."""
    zero = QosTime(sec=0, nsec=0)
    history = QosHistory.KEEP_ALL if depth is None else QosHistory.KEEP_LAST
    return Qos(history, depth or 0, QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def contract_qos(topic: Topic) -> Qos:
    """What the contract says ``topic``'s publishers offer."""
    return rosbag2_qos(topic.qos.depth, latched=topic.qos.latched)


class BagWriter:
    """Context-managed writer: ``with BagWriter(path) as w: w.write(topic, ns, data)``.

    Connections are added as topics are first written or declared (:meth:`add`), with the QoS
    their publishers really offer when the caller knows it (the recorder asks the graph),
    else the contract's.
    """

    def __init__(self, path: str | Path, *, storage: str = "mcap", namespace: str = "/"):
        if storage not in STORAGES:
            raise BagError(f"unknown storage '{storage}': allowed {', '.join(STORAGES)}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} already exists: a bag is never overwritten")
        self.namespace = namespace
        self.writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage])
        self.connections: dict[str, Any] = {}
        self.count = 0

    def __enter__(self) -> "BagWriter":
        try:
            self.writer.open()
        except OSError as e:
            raise BagError(f"{self.path}: cannot create ({e.strerror})") from None
        return self

    def add(self, topic: Topic, offered: Sequence[Qos] | None = None) -> None:
        """Declare ``topic`` (recorded under its name resolved in the namespace)."""
        if topic.name in self.connections:
            return
        self.connections[topic.name] = self.writer.add_connection(
            T.absolute(topic.name, self.namespace), topic.type_name, typestore=typestore(),
            offered_qos_profiles=list(offered) if offered else [contract_qos(topic)])

    def write(self, topic: Topic, ns: int, data: bytes | memoryview) -> None:
        self.add(topic)
        self.writer.write(self.connections[topic.name], ns, bytes(data))
        self.count += 1

    def set_run(self, description: Mapping[str, Any]) -> None:
        """The run description (JSON) as the bag's custom metadata."""
        self.writer.set_custom_data(RUN_KEY, json.dumps(description, sort_keys=True))

    def close(self) -> None:
        self.writer.close()
        meta = self.path / "metadata.yaml"
        if meta.is_file():  # rosbags writes its own name there
            meta.write_text(meta.read_text().replace("ros_distro: rosbags", f"ros_distro: {ROS_DISTRO}"))

    def __exit__(self, *exc) -> None:
        self.close()


# --- reading ------------------------------------------------------------------------------------

@dataclass
class Flight:
    """What a bag holds, one row per control step ``k = 0 .. last`` (NaN where a message is
    missing), and how the flight went."""

    info: dict
    h_ns: int
    t: np.ndarray
    x: np.ndarray  # the truth: hfv/state_true where recorded (the sensor models on), else hfv/state
    x_meas: np.ndarray  # hfv/state: what the sensors gave the controller
    u: np.ndarray
    d: np.ndarray
    dhat: np.ndarray
    adaptation: np.ndarray
    y: np.ndarray
    counts: dict
    planned_steps: int | None
    done: dict | None
    commands: list = field(default_factory=list)  # [(ns, (alpha_c, q_c, theta_c))] the controller tracked
    retunes: list = field(default_factory=list)  # [{t_s, node, parameter, old, new}]

    @property
    def parameters(self) -> dict:
        return self.info.get("parameters", {})

    def gaps(self) -> list[tuple[int, int]]:
        """``[(first missing step, how many)]`` among the states ``0 .. last``: a step is missing
        when its truth or its measured state (what the laws saw) is not in the bag."""
        missing = np.flatnonzero(np.isnan(self.x[:, 0]) | np.isnan(self.x_meas[:, 0]))
        out: list[tuple[int, int]] = []
        for k in missing:
            if out and out[-1][0] + out[-1][1] == k:
                out[-1] = (out[-1][0], out[-1][1] + 1)
            else:
                out.append((int(k), 1))
        return out

    def completeness(self) -> dict:
        """``complete`` (the plant reported the flight completed and every planned step is in),
        ``ends_at_s``, ``planned_duration_s``, the ``gaps`` and the plant's ``status``."""
        last = len(self.t) - 1
        planned = self.planned_steps
        status = None if self.done is None else self.done.get("status")
        gaps = [{"from_s": k * self.h_ns * 1e-9, "steps": n} for k, n in self.gaps()]
        complete = status == "completed" and planned is not None and last >= planned and not gaps
        return {"complete": complete, "status": status, "reason": (self.done or {}).get("reason", ""),
                "ends_at_s": last * self.h_ns * 1e-9,
                "planned_duration_s": None if planned is None else planned * self.h_ns * 1e-9, "gaps": gaps}

    def reference(self) -> np.ndarray:
        """The command scored against: the last one the controller tracked (``hfv/command``),
        else the command parameters."""
        if self.commands:
            return np.asarray(self.commands[-1][1], float)
        p = self.parameters
        try:
            return np.radians([p["alpha_c_deg"], p["q_c_deg_s"], p["theta_c_deg"]])
        except KeyError:
            raise BagError("the bag says nothing of the command (no hfv/command, no command parameters)") from None


def _run_description(path: Path) -> dict:
    """The run description from ``metadata.yaml``'s ``custom_data`` (rosbag2's own format)."""
    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))
        custom = meta["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        raise BagError(f"{path}: metadata.yaml is not rosbag2 metadata") from None
    text = custom.get(RUN_KEY) if isinstance(custom, dict) else None
    if text is None:
        raise BagError(f"{path}: no run description ({RUN_KEY} in metadata.yaml): the flight's parameters are"
                       " unknown, so it cannot be scored")
    try:
        info = json.loads(text)
    except ValueError:
        raise BagError(f"{path}: the run description in metadata.yaml is not valid JSON") from None
    if not isinstance(info, dict) or not isinstance(info.get("parameters"), dict):
        raise BagError(f"{path}: the run description in metadata.yaml has no parameters")
    return info


def _by_name(topic_name: str, namespace: str) -> Topic | None:
    for t in T.RECORDED:
        if T.absolute(t.name, namespace) == topic_name:
            return t
    return None


def read_bag(path: str | Path) -> Flight:
    """A recorded flight, one row per step up to the last state received.

    Raises:
        BagError: missing path, not a bag, truncated or unreadable storage, no run description.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if not path.is_dir() or not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: not a rosbag2 directory (no metadata.yaml; a bag killed while recording"
                       " needs `mcap recover` and `ros2 bag reindex` first)")
    ts = typestore()
    rows: dict[str, list] = {t.name: [] for t in T.RECORDED}
    try:
        info = _run_description(path)
        with Reader(path) as reader:
            namespace = info.get("namespace", "/")
            wanted = {c.id: _by_name(c.topic, namespace) for c in reader.connections}
            conns = [c for c in reader.connections if wanted[c.id] is not None]
            read = {c.id: 0 for c in conns}
            # an empty connection list would read every topic: none recorded is none read
            for conn, stamp, raw in reader.messages(connections=conns) if conns else ():
                rows[wanted[conn.id].name].append((stamp, ts.deserialize_cdr(raw, conn.msgtype)))
                read[conn.id] += 1
            for c in conns:  # metadata.yaml counts what it was written for: another storage disagrees
                if read[c.id] != c.msgcount:
                    raise BagError(f"{path}: metadata.yaml counts {c.msgcount} messages on {c.topic}, the storage"
                                   f" holds {read[c.id]}: the metadata is not this storage's; put back the"
                                   " metadata.yaml recorded with it (`ros2 bag reindex` would rebuild one"
                                   " without the run description, which scoring needs)")
    except BagError:
        raise
    except Exception as e:  # noqa: BLE001 - rosbags raises many types for damaged files
        raise BagError(f"{path}: unreadable bag ({type(e).__name__}: {e})") from None
    p = info["parameters"]
    if "control_rate_hz" not in p:
        raise BagError(f"{path}: the run description has no control_rate_hz: cannot index steps")
    h_ns = int(round(1e9 / p["control_rate_hz"]))
    states = rows[T.STATE.name]
    if not states:
        raise BagError(f"{path}: no {T.STATE.name} messages")
    n = max(T.stamp_ns(m.header.stamp) for _, m in states) // h_ns + 1

    def steps(topic: Topic, width: int, values) -> np.ndarray:
        a = np.full((n, width), np.nan)
        for _, m in rows[topic.name]:
            k = T.stamp_ns(m.header.stamp) // h_ns
            v = values(m)
            if k < n and len(v) == width:
                a[k] = v
        return a

    vec = lambda m: (m.vector.x, m.vector.y, m.vector.z)  # noqa: E731
    pos = lambda m: tuple(m.position)  # noqa: E731
    done = None
    for _, m in rows[T.DONE.name]:
        try:
            done = json.loads(m.data)
        except ValueError:
            pass
    commands = [(T.stamp_ns(m.header.stamp), vec(m)) for _, m in rows[T.COMMAND.name]]
    duration, rate = p.get("duration_s"), p.get("control_rate_hz")
    planned = int(round(duration * 1e9 / h_ns)) if duration is not None and rate else None
    x_meas = steps(T.STATE, 3, vec)
    truth = steps(T.STATE_TRUE, 3, vec) if rows[T.STATE_TRUE.name] else x_meas
    return Flight(info=info, h_ns=h_ns, t=np.arange(n) * h_ns * 1e-9,
                  x=truth, x_meas=x_meas, u=steps(T.ELEVATOR_CMD, 1, pos)[:, 0], d=steps(T.DISTURBANCE, 3, vec),
                  dhat=steps(T.ESTIMATE, 3, vec), adaptation=steps(T.ADAPTATION_TOPIC, len(T.ADAPTATION), pos),
                  y=steps(T.OUTPUTS_TOPIC, len(T.OUTPUTS), pos), counts={k: len(v) for k, v in rows.items()},
                  planned_steps=planned, done=done, commands=commands,
                  retunes=_retunes(info, rows[T.PARAMETER_EVENTS.name], rows[T.APPLIED.name], namespace))


def parameter_value(v) -> Any:
    """A rcl_interfaces/ParameterValue as a plain value."""
    kind = v.type
    fields = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value", 5: "byte_array_value",
              6: "bool_array_value", 7: "integer_array_value", 8: "double_array_value", 9: "string_array_value"}
    if kind not in fields:
        return None
    out = getattr(v, fields[kind])
    return out.tolist() if hasattr(out, "tolist") else (list(out) if isinstance(out, (list, tuple)) else out)


def _retunes(info: Mapping[str, Any], events: Iterable, applied: Iterable, namespace: str) -> list[dict]:
    """The live changes of the flight's nodes' parameters, with the value each replaced: ``t_s``
    the time of the step from which the node applied it (its ``hfv/applied``), ``set_s`` when
    the recorder heard it made (``/parameter_events``, stamped with the flight time it had then),
    and ``applied`` whether the node said so (a bag recorded before hfv/applied: ``t_s`` is
    ``set_s``).

    Declarations (``new_parameters``: a node starting up) and events that repeat the value a
    node already had (the recorder joined before the node had announced it) are not changes."""
    current = {node: dict(params) for node, params in info.get("nodes", {}).items()}
    flown: dict[tuple[str, str], list[tuple[int, Any]]] = {}
    for stamp, ev in applied:
        for prm in ev.changed_parameters:
            flown.setdefault((ev.node, prm.name), []).append((T.stamp_ns(ev.stamp), parameter_value(prm.value)))
    out = []
    for stamp, ev in events:
        node = ev.node
        if node not in current:
            continue
        for prm in ev.new_parameters:
            current[node].setdefault(prm.name, parameter_value(prm.value))
        for prm in ev.changed_parameters:
            new = parameter_value(prm.value)
            old = current[node].get(prm.name)
            current[node][prm.name] = new
            if old == new:
                continue
            said = flown.get((node, prm.name), [])
            at = next((i for i, (_, v) in enumerate(said) if v == new), None)
            t_ns = said.pop(at)[0] if at is not None else stamp
            out.append({"t_s": t_ns * 1e-9, "set_s": stamp * 1e-9, "applied": at is not None, "node": node,
                        "parameter": prm.name, "old": old, "new": new})
    return out


def flown_laws(retunes: Iterable[Mapping[str, Any]], law: str | None) -> str | None:
    """What flew when the law was switched mid-flight: ``hybrid -> nominal at 1.011 s`` (None when
    it was not)."""
    switches = [r for r in retunes if r["parameter"] == "law" and r["node"].endswith("/controller")]
    if not switches or law is None:
        return None
    return law + "".join(f" -> {r['new']} at {r['t_s']:.3f} s" for r in switches)


def score_bag(path: str | Path, *, metrics_params: Mapping[str, Any] | None = None) -> dict:
    """The flight's metrics from the bag alone, with the same functions as the live run, and
    whether the flight can be trusted as a whole: an incomplete flight (it ended before its
    planned end, or has missing steps) gets no settling time, no verdict and no ess."""
    f = read_bag(path)
    p = f.parameters
    mp = {"metrics.band_pct": 2.0, "metrics.ess_window_s": 2.0, "metrics.channels": ["theta"],
          **{k: v for k, v in p.items() if k.startswith("metrics.")}, **(metrics_params or {})}
    try:
        r = f.reference()
    except BagError as e:
        raise BagError(f"{path}: {e}") from None
    whole = f.completeness()
    scored = metrics.score(f.t, f.x, r, band_pct=mp["metrics.band_pct"], window_s=mp["metrics.ess_window_s"],
                           scored=mp["metrics.channels"])
    if not whole["complete"]:
        metrics.withhold(scored)
    info = f.info
    return {"bag": str(path), "scenario": info.get("scenario"),
            "law": flown_laws(f.retunes, info.get("law")) or info.get("law"), "seed": info.get("seed"),
            "duration_s": p.get("duration_s"), "rate_hz": p.get("control_rate_hz"),
            "changed_from_scenario": changed_from_scenario(p), "ess_window_s": mp["metrics.ess_window_s"], **whole,
            "scored_on": T.STATE_TRUE.name if f.counts[T.STATE_TRUE.name] else T.STATE.name, "command_rad": [float(v) for v in r], "retunes": f.retunes,
            "missing_nodes": info.get("missing_nodes", []), "disagreements": info.get("disagreements", {}),
            **({"realtime": f.done["realtime"]} if f.done and "realtime" in f.done else {}), **scored}


def bags_in(path: str | Path) -> list[Path]:
    """``path`` if it is a bag, else the bags directly inside it (what ``make demo`` writes)."""
    path = Path(path)
    if path.is_dir() and not (path / "metadata.yaml").exists():
        inner = sorted(d for d in path.iterdir() if d.is_dir() and (d / "metadata.yaml").is_file())
        if inner:
            return inner
    return [path]


def describe_incomplete(res: Mapping[str, Any]) -> str:
    """One line: why a scored bag is not a whole flight."""
    parts = []
    planned = res.get("planned_duration_s")
    if res.get("status") is None:
        parts.append("no end-of-flight report")
    elif res["status"] == "realtime_missed":  # flown to its end, but slower or later than asked
        return f"realtime_missed: {res.get('reason') or 'not a realtime flight'}"
    elif res["status"] != "completed":
        parts.append(f"the plant ended it: {res['status']}" + (f" ({res['reason']})" if res.get("reason") else ""))
    if planned is not None and res["ends_at_s"] < planned - 1e-12:
        parts.append(f"ends at t = {res['ends_at_s']:.2f} s of {planned:g} s")
    for g in res.get("gaps", []):
        parts.append(f"{g['steps']} step{'s' if g['steps'] != 1 else ''} missing from t = {g['from_s']:.3f} s")
    return "incomplete: " + "; ".join(parts or ["not a whole flight"])
