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

A bag cut short (the recorder killed, a full disk, a copy cut off) is read up to its last whole
record: an MCAP's with the mcap library's non-seeking reader, where rosbags refuses it (it
needs the summary and footer at the end), and the flight read is incomplete
(:attr:`Flight.damage`); :func:`salvage` writes a whole bag of it. A sqlite3 storage cut short
is refused: rosbags opens none with pages missing.
"""
from __future__ import annotations

import json
import shutil
import struct
from collections import Counter
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, BinaryIO, Callable, Iterable, Iterator, Mapping, NamedTuple, Sequence, cast

import numpy as np
import yaml
from mcap import records as mcap_records
from mcap.opcode import Opcode
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.interfaces import (ConnectionExtRosbag2, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_typestore

from hfv_plant import metrics
from hfv_control import topics as T
from hfv_plant.plant import period_ns, step_count
from hfv_plant.topics import Topic
from hfv_control.core.base import reference_from_params
from hfv_control.sim.scenarios import changed_from_scenario

#: The custom-metadata key of the run description.
RUN_KEY = "hfv_control.run"
#: The custom-metadata key of a salvaged bag's origin (:func:`salvage`).
SALVAGE_KEY = "hfv_control.salvaged"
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
        self.copied: dict[tuple[str, str], Any] = {}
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

    def copy(self, topic: Recorded, ns: int, data: bytes | memoryview) -> None:
        """Write a message as another bag recorded it: its topic's name, type and offered QoS."""
        key = (topic.topic, topic.msgtype)
        if key not in self.copied:
            self.copied[key] = self.writer.add_connection(topic.topic, topic.msgtype, typestore=typestore(),
                                                          offered_qos_profiles=list(topic.qos))
        self.writer.write(self.copied[key], ns, bytes(data))
        self.count += 1

    def set_run(self, description: Mapping[str, Any]) -> None:
        """The run description (JSON) as the bag's custom metadata."""
        self.writer.set_custom_data(RUN_KEY, json.dumps(description, sort_keys=True))

    def set_custom(self, key: str, text: str) -> None:
        """One entry of the bag's custom metadata, as another bag had it."""
        self.writer.set_custom_data(key, text)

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
    damage: str | None = None  # where the reading of a storage cut short stopped (None: whole)
    salvaged: dict | None = None  # what the bag was salvaged from (SALVAGE_KEY)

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
        """``complete`` (the storage is whole, the plant reported the flight completed and every
        planned step is in), ``ends_at_s``, ``planned_duration_s``, the ``gaps``, the plant's
        ``status`` and the storage's ``damage`` (None when whole)."""
        last = len(self.t) - 1
        planned = self.planned_steps
        status = None if self.done is None else self.done.get("status")
        gaps = [{"from_s": k * self.h_ns * 1e-9, "steps": n} for k, n in self.gaps()]
        complete = (status == "completed" and planned is not None and last >= planned and not gaps
                    and self.damage is None)
        return {"complete": complete, "status": status, "reason": (self.done or {}).get("reason", ""),
                "ends_at_s": last * self.h_ns * 1e-9,
                "planned_duration_s": None if planned is None else planned * self.h_ns * 1e-9, "gaps": gaps,
                "damage": self.damage}

    def reference(self) -> np.ndarray:
        """The command scored against: the last one the controller tracked (``hfv/command``),
        else the command parameters."""
        if self.commands:
            return np.asarray(self.commands[-1][1], float)
        p = self.parameters
        try:
            return reference_from_params(p)
        except KeyError:
            raise BagError("the bag says nothing of the command (no hfv/command, no command parameters)") from None


def _metadata(path: Path) -> dict | None:
    """``metadata.yaml``'s ``rosbag2_bagfile_information`` (None when the bag has none)."""
    if not (path / "metadata.yaml").is_file():
        return None
    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
        raise BagError(f"{path}: metadata.yaml is not rosbag2 metadata") from None
    if not isinstance(meta, dict):
        raise BagError(f"{path}: metadata.yaml is not rosbag2 metadata")
    return meta


def _run_description(path: Path, custom: Mapping[str, str] | None) -> dict:
    """The run description from ``metadata.yaml``'s ``custom_data`` (rosbag2's own format)."""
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


class Recorded(NamedTuple):
    """A topic as a bag records it; ``counted``: the messages metadata.yaml counts on it (None
    without metadata.yaml)."""

    topic: str
    msgtype: str
    qos: tuple[Qos, ...]
    counted: int | None


@dataclass
class Storage:
    """A bag's storage open for reading (:func:`open_storage`).

    ``damage`` is None when the storage is whole; else it says where the reading stopped
    (``truncated: 812 bytes after the last whole record``), and :meth:`messages` gives every
    whole message before that. ``custom`` is metadata.yaml's ``custom_data`` (None without
    metadata.yaml: the run description is lost)."""

    path: Path
    kind: str  # a key of STORAGES
    topics: list[Recorded]
    custom: dict | None
    damage: str | None
    _read: Callable[[], Iterable[tuple[Recorded, int, bytes]]] = field(repr=False)

    def messages(self) -> Iterator[tuple[Recorded, int, bytes]]:
        """``(topic, log time ns, serialized bytes)`` of every message read, in log-time order.

        Raises (once all are read) BagError when metadata.yaml counts other messages than the
        storage holds: its own storage whole holds as many on every topic; cut short, no more."""
        read: Counter = Counter()
        for topic, stamp, raw in self._read():
            read[topic.topic, topic.msgtype] += 1
            yield topic, stamp, raw
        for t in self.topics:
            n = read[t.topic, t.msgtype]
            if t.counted is not None and (n != t.counted if self.damage is None else n > t.counted):
                raise BagError(f"{self.path}: metadata.yaml counts {t.counted} messages on {t.topic}, the storage"
                               f" holds {n}: {_FOREIGN}")


_FOREIGN = ("the metadata is not this storage's; put back the metadata.yaml recorded with it (`ros2 bag reindex`"
            " would rebuild one without the run description, which scoring needs)")


def _bag_dir(path: str | Path) -> Path:
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if not path.is_dir():
        raise BagError(f"{path}: not a rosbag2 directory (a bag is a directory with a metadata.yaml)")
    return path


def _storage_files(path: Path) -> list[Path]:
    return sorted(f for f in path.iterdir() if f.suffix in (".mcap", ".db3") and f.is_file())


def _no_metadata(path: Path) -> BagError:
    """What a bag directory without metadata.yaml is (a recorder killed before it closed the bag)."""
    files = _storage_files(path)
    if not files:
        return BagError(f"{path}: not a rosbag2 directory (no metadata.yaml, no .mcap or .db3 file)")
    lost = (f"{path}: no metadata.yaml (a recorder killed before it closed the bag leaves none), so no run"
            " description: the flight's parameters are unknown and it cannot be scored")
    if len(files) == 1 and files[0].suffix == ".mcap":
        return BagError(f"{lost}; `hfv-score --salvage {path} OUT` still writes what its MCAP holds into a whole"
                        " bag, without them")
    if any(f.suffix == ".db3" for f in files):
        return BagError(f"{lost}, nor salvaged: rosbags opens a sqlite3 storage only with its metadata.yaml (and"
                        " a recorder killed before it closed a sqlite3 bag has committed no message to it)")
    return BagError(f"{lost} ({len(files)} storage files)")


@contextmanager
def open_storage(path: str | Path) -> Iterator[Storage]:
    """The bag at ``path`` open for reading: with rosbags when it can read the storage; an MCAP
    it cannot (cut short: a crash, a full disk, a copy cut off; or without metadata.yaml) with
    the mcap library's non-seeking reader, up to the last whole record.

    Raises:
        BagError: not a bag, no storage to read, a sqlite3 storage cut short, metadata of
        another storage.
    """
    path = _bag_dir(path)
    meta = _metadata(path)
    if meta is None:
        files = _storage_files(path)
        if len(files) != 1 or files[0].suffix != ".mcap":
            raise _no_metadata(path)
        yield _read_mcap_storage(path, files[0], None, None)
        return
    kind = meta.get("storage_identifier")
    files = [path / Path(str(f)).name for f in meta.get("relative_file_paths") or []]
    if kind == "sqlite3" and len(files) == 1 and files[0].is_file() and (cut := _sqlite_cut(files[0])):
        # sqlite would read the missing bytes as zeros (or refuse the database whole)
        raise BagError(f"{path}: the sqlite3 storage is cut short ({cut}): rosbags opens no sqlite3 database"
                       " with pages missing, so nothing of it can be read or salvaged")
    with ExitStack() as stack:
        try:
            reader = stack.enter_context(Reader(path))
        except Exception as e:  # noqa: BLE001 - rosbags raises many types for damaged files
            refused = f"{type(e).__name__}: {e}"
            if not (kind == "mcap" and len(files) == 1 and files[0].is_file() and files[0].stat().st_size):
                raise BagError(f"{path}: unreadable bag ({refused})") from None
            storage = _read_mcap_storage(path, files[0], meta, refused)
        else:
            # rosbags opened it: metadata.yaml names a storage it knows, and its connections are rosbag2's
            assert isinstance(kind, str)
            topics = {c.id: Recorded(c.topic, c.msgtype, tuple(cast(ConnectionExtRosbag2, c.ext).offered_qos_profiles),
                                     c.msgcount)
                      for c in reader.connections}

            def read() -> Iterator[tuple[Recorded, int, bytes]]:
                for conn, stamp, raw in reader.messages():
                    yield topics[conn.id], stamp, raw

            storage = Storage(path, kind, list(topics.values()), meta.get("custom_data"), None, read)
        yield storage


def _sqlite_cut(file: Path) -> str | None:
    """How much of a sqlite3 database its file lacks, from the page count of its header (None:
    none, or no valid header to tell)."""
    with open(file, "rb") as f:
        head = f.read(100)
    if len(head) < 100 or not head.startswith(b"SQLite format 3\0") or head[24:28] != head[92:96]:
        return None  # the page count is valid only when its change counter matches (sqlite's rule)
    page = struct.unpack(">H", head[16:18])[0]
    size, expected = file.stat().st_size, (65536 if page == 1 else page) * struct.unpack(">I", head[28:32])[0]
    return f"{expected - size} of its {expected} bytes missing" if size < expected else None


class _Unreadable(Exception):
    """Not one whole MCAP record, and not because the file is cut short (its first record's error)."""


class _Cut(Exception):
    """The file ends inside the record being read."""


class _WholeReads:
    """An MCAP file as the mcap stream reader reads it, each read all or nothing: the reader
    takes a short read for the whole field (a chunk cut short would parse as a shorter chunk,
    its last message as a shorter message: invented)."""

    def __init__(self, f: BinaryIO, size: int):
        self.f, self.size, self.pos = f, size, 0

    def read(self, n: int) -> bytes:
        if self.pos + n > self.size:
            raise _Cut
        data = self.f.read(n)
        if len(data) < n:
            raise _Cut
        self.pos += n
        return data


def _read_mcap(file: Path) -> tuple[dict, dict, list, str | None]:
    """Every whole record of an MCAP file, read in order by the mcap library's non-seeking
    reader until a record is cut short or cannot be read: the schemas, channels and messages
    read, and why it stopped (None: the file is whole, to its footer and closing magic)."""
    size = file.stat().st_size
    schemas: dict[int, mcap_records.Schema] = {}
    channels: dict[int, mcap_records.Channel] = {}
    messages: list[mcap_records.Message] = []

    def take(records: Iterable) -> None:
        for r in records:
            if isinstance(r, mcap_records.Message):
                messages.append(r)
            elif isinstance(r, mcap_records.Channel):
                channels[r.id] = r
            elif isinstance(r, mcap_records.Schema):
                schemas[r.id] = r

    with open(file, "rb") as f:
        src = _WholeReads(f, size)
        end = 0  # where the last whole record ends
        try:
            # no size limit: _WholeReads refuses a read past the end before reading it, so a record
            # longer than what is left is a cut, whatever its length says
            # _WholeReads has the read(n) the stream reader calls (and nothing else of a file)
            stream = StreamReader(cast(IO[bytes], src), emit_chunks=True, validate_crcs=True, record_size_limit=None)
            for rec in stream.records:
                take(breakup_chunk(rec, validate_crc=True) if isinstance(rec, mcap_records.Chunk) else (rec,))
                end = src.pos
            return schemas, channels, messages, None
        except _Cut:
            f.seek(end)
            records, end = _cut_chunk(f.read(), end)
            take(records)
            if end == 0:
                why = f"truncated: {size} bytes, not one whole record"
            elif end == size:
                why = "truncated: no footer after the last whole record"
            else:
                why = f"truncated: {size - end} bytes after the last whole record"
        except Exception as e:  # noqa: BLE001 - the mcap reader raises many types for damaged records
            if end == 0:
                raise _Unreadable(f"{type(e).__name__}: {e}") from None
            why = (f"damaged: the record at byte {end} is unreadable ({type(e).__name__}: {e}): {size - end} bytes"
                   " after the last whole record not read")
    return schemas, channels, messages, why


def _cut_chunk(data: bytes, start: int) -> tuple[list, int]:
    """The whole records at the start of an uncompressed chunk record cut short (``data``: from
    its opcode at byte ``start`` to the end of the file), and where the last of them ends in
    the file. None of a compressed chunk: its records cannot be told apart before it is whole."""
    fixed = 1 + 8 + 8 + 8 + 8 + 4  # opcode, record length, start and end times, size, crc
    if len(data) < fixed + 4 or data[0] != Opcode.CHUNK:
        return [], start
    (n,) = struct.unpack_from("<I", data, fixed)
    at = fixed + 4 + n + 8  # the records, after the compression's name and their length
    if data[fixed + 4:fixed + 4 + n] != b"" or len(data) < at:
        return [], start
    body = data[at:at + struct.unpack_from("<Q", data, at - 8)[0]]
    whole = 0
    while whole + 9 <= len(body) and whole + 9 + struct.unpack_from("<Q", body, whole + 1)[0] <= len(body):
        whole += 9 + struct.unpack_from("<Q", body, whole + 1)[0]
    if not whole:
        return [], start
    records = breakup_chunk(mcap_records.Chunk(compression="", data=body[:whole], message_start_time=0,
                                               message_end_time=0, uncompressed_crc=0, uncompressed_size=whole))
    return records, start + at + whole


def _read_mcap_storage(path: Path, file: Path, meta: Mapping[str, Any] | None, refused: str | None) -> Storage:
    """:func:`_mcap_storage`, any failure a BagError (``refused``: why rosbags could not read it,
    the clearer word for a file that is no MCAP at all)."""
    try:
        return _mcap_storage(path, file, meta)
    except BagError:
        raise
    except _Unreadable as e:
        raise BagError(f"{path}: unreadable bag ({refused or e})") from None
    except Exception as e:  # noqa: BLE001 - damage the mcap reader does not name
        raise BagError(f"{path}: unreadable bag ({type(e).__name__}: {e})") from None


def _mcap_storage(path: Path, file: Path, meta: Mapping[str, Any] | None) -> Storage:
    """An MCAP storage read with the mcap library's non-seeking reader; its topics those of
    ``meta`` (metadata.yaml's) when there is one, else its channels'."""
    schemas, channels, messages, why = _read_mcap(file)
    if meta is None:
        found = {(c.topic, schemas[c.schema_id].name): Recorded(
            c.topic, schemas[c.schema_id].name, tuple(parse_qos(c.metadata.get("offered_qos_profiles", ""))), None)
            for c in channels.values()}
    else:
        found = {(t["topic_metadata"]["name"], t["topic_metadata"]["type"]): Recorded(
            t["topic_metadata"]["name"], t["topic_metadata"]["type"],
            tuple(parse_qos(t["topic_metadata"].get("offered_qos_profiles") or [])), t["message_count"])
            for t in meta.get("topics_with_message_count") or []}
    by_channel = {}
    for c in channels.values():
        name = schemas[c.schema_id].name
        if (c.topic, name) not in found:
            raise BagError(f"{path}: the storage records {c.topic} ({name}), which metadata.yaml does not list:"
                           f" {_FOREIGN}")
        by_channel[c.id] = found[c.topic, name]
    # rosbags gives log-time order; the file has the order they were written in
    ordered = sorted(messages, key=lambda m: m.log_time)
    return Storage(path, "mcap", list(found.values()), None if meta is None else meta.get("custom_data"), why,
                   lambda: ((by_channel[m.channel_id], m.log_time, m.data) for m in ordered))


def _by_name(topic_name: str, namespace: str) -> Topic | None:
    for t in T.RECORDED:
        if T.absolute(t.name, namespace) == topic_name:
            return t
    return None


def read_bag(path: str | Path) -> Flight:
    """A recorded flight, one row per step up to the last state received; from a storage cut
    short, up to its last whole record (``damage`` says where it stopped).

    Raises:
        BagError: missing path, not a bag, no metadata.yaml, unreadable storage, no run
        description, no state.
    """
    path = _bag_dir(path)
    meta = _metadata(path)
    if meta is None:
        raise _no_metadata(path)
    info = _run_description(path, meta.get("custom_data"))
    ts = typestore()
    rows: dict[str, list] = {t.name: [] for t in T.RECORDED}
    with open_storage(path) as storage:
        namespace = info.get("namespace", "/")
        try:
            wanted = {(t.topic, t.msgtype): _by_name(t.topic, namespace) for t in storage.topics}
            for topic, stamp, raw in storage.messages():
                if (kept := wanted.get((topic.topic, topic.msgtype))) is not None:
                    rows[kept.name].append((stamp, ts.deserialize_cdr(raw, topic.msgtype)))
        except BagError:
            raise
        except Exception as e:  # noqa: BLE001 - rosbags raises many types for damaged files
            raise BagError(f"{path}: unreadable bag ({type(e).__name__}: {e})") from None
    p = info["parameters"]
    if "control_rate_hz" not in p:
        raise BagError(f"{path}: the run description has no control_rate_hz: cannot index steps")
    h_ns = period_ns(p["control_rate_hz"])
    states = rows[T.STATE.name]
    if not states:
        raise BagError(f"{path}: no {T.STATE.name} messages" + (f" ({storage.damage})" if storage.damage else ""))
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
    planned = step_count(p) if duration is not None and rate else None
    x_meas = steps(T.STATE, 3, vec)
    truth = steps(T.STATE_TRUE, 3, vec) if rows[T.STATE_TRUE.name] else x_meas
    return Flight(info=info, h_ns=h_ns, t=np.arange(n) * h_ns * 1e-9,
                  x=truth, x_meas=x_meas, u=steps(T.ELEVATOR_CMD, 1, pos)[:, 0], d=steps(T.DISTURBANCE, 3, vec),
                  dhat=steps(T.ESTIMATE, 3, vec), adaptation=steps(T.ADAPTATION_TOPIC, len(T.ADAPTATION), pos),
                  y=steps(T.OUTPUTS_TOPIC, len(T.OUTPUTS), pos), counts={k: len(v) for k, v in rows.items()},
                  planned_steps=planned, done=done, commands=commands,
                  retunes=_retunes(info, rows[T.PARAMETER_EVENTS.name], rows[T.APPLIED.name], namespace),
                  damage=storage.damage, salvaged=_salvaged((storage.custom or {}).get(SALVAGE_KEY)))


def _salvaged(text: str | None) -> dict | None:
    try:
        return json.loads(text) if text else None
    except ValueError:
        return None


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


def law_switches(retunes: Iterable[Mapping[str, Any]], law: str | None) -> list[Mapping[str, Any]]:
    """The retunes that switched the law the controller flies (from ``law``, the start law): one
    each, though the observer announces the same switch."""
    out: list[Mapping[str, Any]] = []
    for r in retunes:
        flying = out[-1]["new"] if out else law
        if r["parameter"] == "law" and r["node"].endswith("/controller") and r["new"] != flying:
            out.append(r)
    return out


def laws_flown(retunes: Iterable[Mapping[str, Any]], law: str | None) -> list[str | None]:
    """The start law, then each one the controller was switched to."""
    return [law, *(r["new"] for r in law_switches(retunes, law))]


def law_label(retunes: Iterable[Mapping[str, Any]], law: str | None) -> str | None:
    """What a flight's rows call its law: the start law ``law``, or, when the controller was
    switched mid-flight, ``hybrid -> nominal at 1.011 s``."""
    switches = law_switches(retunes, law)
    if not switches or law is None:
        return law
    return law + "".join(f" -> {r['new']} at {r['t_s']:.3f} s" for r in switches)


def score_bag(path: str | Path, *, metrics_params: Mapping[str, Any] | None = None) -> dict:
    """The flight's metrics from the bag alone, with the same functions as the live run, and
    whether the flight can be trusted as a whole: an incomplete flight (it ended before its
    planned end, has missing steps, or its storage was cut short) gets no settling time, no
    verdict and no ess. A salvaged bag says from what (``salvaged``)."""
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
            "law": law_label(f.retunes, info.get("law")), "seed": info.get("seed"),
            "duration_s": p.get("duration_s"), "rate_hz": p.get("control_rate_hz"),
            "changed_from_scenario": changed_from_scenario(p), "ess_window_s": mp["metrics.ess_window_s"], **whole,
            "scored_on": T.STATE_TRUE.name if f.counts[T.STATE_TRUE.name] else T.STATE.name,
            "command_rad": [float(v) for v in r], "retunes": f.retunes,
            "missing_nodes": info.get("missing_nodes", []), "disagreements": info.get("disagreements", {}),
            **({"realtime": f.done["realtime"]} if f.done and "realtime" in f.done else {}),
            **({"salvaged": f.salvaged} if f.salvaged else {}), **scored}


def bags_in(path: str | Path) -> list[Path]:
    """``path`` if it is a bag, else the bags directly inside it (what ``make demo`` writes),
    those a killed recorder left without metadata.yaml too (to be reported, not passed over)."""
    path = Path(path)
    if path.is_dir() and not (path / "metadata.yaml").exists() and not _storage_files(path):
        inner = sorted(d for d in path.iterdir()
                       if d.is_dir() and ((d / "metadata.yaml").is_file() or _storage_files(d)))
        if inner:
            return inner
    return [path]


def describe_incomplete(res: Mapping[str, Any]) -> str:
    """One line: why a scored bag is not a whole flight."""
    parts = [res["damage"]] if res.get("damage") else []
    planned = res.get("planned_duration_s")
    if res.get("status") is None:
        parts.append("no end-of-flight report")
    elif res["status"] == "realtime_missed":  # flown to its end, but slower or later than asked
        missed = f"realtime_missed: {res.get('reason') or 'not a realtime flight'}"
        if not parts:
            return missed
        parts.append(missed)
    elif res["status"] != "completed":
        parts.append(f"the plant ended it: {res['status']}" + (f" ({res['reason']})" if res.get("reason") else ""))
    if planned is not None and res["ends_at_s"] < planned - 1e-12:
        parts.append(f"ends at t = {res['ends_at_s']:.2f} s of {planned:g} s")
    for g in res.get("gaps", []):
        parts.append(f"{g['steps']} step{'s' if g['steps'] != 1 else ''} missing from t = {g['from_s']:.3f} s")
    return "incomplete: " + "; ".join(parts or ["not a whole flight"])


def salvage(path: str | Path, out: str | Path) -> dict:
    """Write ``out``, a new, whole bag (the storage of ``path``'s) of every message the bag at
    ``path`` holds before its damage, on the topics it recorded them on, with its
    metadata.yaml's custom data (the run description) as it was and, under
    :data:`SALVAGE_KEY`, what it was salvaged from. A bag without metadata.yaml gives one
    without the run description: its parameters are unknown.

    Returns ``messages``, ``first_s`` and ``last_s`` (log times), ``damage`` (None: ``path``
    was whole) and ``run`` (whether the run description came along).

    Raises:
        BagError: ``path`` cannot be read or holds no whole message, ``out`` exists or cannot
        be written.
    """
    path, out = Path(path), Path(out)
    with open_storage(path) as storage:
        try:
            messages = list(storage.messages())
        except BagError:
            raise
        except Exception as e:  # noqa: BLE001 - rosbags raises many types for damaged files
            raise BagError(f"{path}: unreadable bag ({type(e).__name__}: {e})") from None
    if not messages:
        raise BagError(f"{path}: nothing to salvage, not one whole message"
                       + (f" ({storage.damage})" if storage.damage else ""))
    custom = dict(storage.custom or {})
    writer = BagWriter(out, storage=storage.kind)  # refuses an existing out
    try:
        with writer as w:
            for topic, stamp, raw in messages:
                w.copy(topic, stamp, raw)
            for key, text in custom.items():
                w.set_custom(key, text)
            w.set_custom(SALVAGE_KEY, json.dumps({"from": str(path), "damage": storage.damage,
                                                  "messages": len(messages)}, sort_keys=True))
    except Exception as e:  # noqa: BLE001 - a full disk, a type the typestore lacks: none half written
        shutil.rmtree(out, ignore_errors=True)
        if isinstance(e, BagError):
            raise
        why = e.strerror if isinstance(e, OSError) else f"{type(e).__name__}: {e}"
        raise BagError(f"{out}: cannot write ({why})") from None
    return {"messages": len(messages), "first_s": messages[0][1] * 1e-9, "last_s": messages[-1][1] * 1e-9,
            "damage": storage.damage, "run": RUN_KEY in custom}
