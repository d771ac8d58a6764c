"""ROS 2 bags in MCAP, written the way rosbag2's MCAP storage writes them.

A :class:`BagWriter` makes one ``.mcap`` file that ``ros2 bag info`` /
``ros2 bag play`` (rosbag2's MCAP storage, the default since Iron), Foxglove
and PlotJuggler open as a ROS 2 bag. What rosbag2 (Jazzy,
``rosbag2_storage_mcap/src/mcap_storage.cpp`` and
``rosbag2_cpp/.../local_message_definition_source.cpp``) writes, and so this
module too:

* header profile ``ros2``;
* one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``,
  data = the complete message definition (:func:`message_definition`);
* one channel per topic: message encoding ``cdr``, metadata
  ``offered_qos_profiles`` (the publishers' QoS as YAML, :func:`qos_profiles_yaml`)
  and ``topic_type_hash`` (``RIHS01_...``, from the type's ``.json`` description);
* messages: the CDR bytes (``rclpy.serialization.serialize_message``, or a
  raw subscription's bytes), ``log_time`` = receipt time, ``publish_time`` =
  send time, in ns;
* on close, a metadata record ``rosbag2`` whose ``serialized_metadata`` is the
  bag's ``metadata.yaml`` content (version 9, ``ros_distro``, topics with their
  message counts).

The ``.msg`` files are read from the installed message packages' share
directories (:func:`share_directory`): the ament index when it is set up
(a sourced ROS install), else the ``share/`` of the prefix the package's
Python module is installed under (the PyPI wheels put ``share/`` next to
``lib/python3.X/site-packages``).

Needs the ``mcap`` package (PyPI; ``pip install mcap``) and rclpy.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message

#: Schema encoding of a complete ``.msg`` definition (rosbag2 ``ros2msg``).
SCHEMA_ENCODING = "ros2msg"
#: Message encoding of the channels (rosbag2 ``serialization_format``).
MESSAGE_ENCODING = "cdr"
#: MCAP header profile of a ROS 2 bag.
PROFILE = "ros2"
#: Version of the ``metadata.yaml`` content rosbag2 Jazzy writes (``BagMetadata::version``).
METADATA_VERSION = 9
#: Line between a definition and the next dependency's (``MSG: <type>`` follows).
DELIMITER = "=" * 80 + "\n"
#: Distribution written when ``ROS_DISTRO`` is not set (the PyPI wheels are Jazzy's).
DEFAULT_ROS_DISTRO = "jazzy"

_PRIMITIVE_TYPES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                              "int32", "uint32", "int64", "uint64", "string"})
# The regular expressions of rosbag2's LocalMessageDefinitionSource.
_TYPE_NAME = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$")
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_MAX_DEPTH = 50


class BagError(RuntimeError):
    """A bag cannot be written: unknown type, missing definition, unregistered topic."""


# ----------------------------------------------------------- message types
def type_name(msg_type: type) -> str:
    """``pkg/msg/Type`` of a generated message class (e.g. ``nav_msgs/msg/Odometry``)."""
    parts = msg_type.__module__.split(".")
    if len(parts) < 2 or parts[1] != "msg":
        raise BagError(f"{msg_type!r} is not a generated ROS message class")
    return f"{parts[0]}/msg/{msg_type.__name__}"


def message_class(name: str) -> type:
    """The message class of ``pkg/msg/Type`` (or ``pkg/Type``).

    Raises:
        BagError: if the name is malformed or the package does not have the type.
    """
    match = _TYPE_NAME.match(name)
    if match is None:
        raise BagError(f"message type {name!r} is not pkg/msg/Type")
    try:
        return getattr(importlib.import_module(f"{match[1]}.msg"), match[2])
    except (ImportError, AttributeError) as error:
        raise BagError(f"message type {name!r} not found: {error}") from None


def share_directory(package: str) -> Path:
    """The ``share/<package>`` directory holding the package's ``msg/*.msg`` files.

    Tried in order: the ament index (``AMENT_PREFIX_PATH``, a sourced ROS
    install or colcon workspace); ``<prefix>/share/<package>`` for the prefix
    the package's Python module is installed under (``<prefix>/lib/pythonX.Y/
    site-packages/<package>``, as with the PyPI wheels, apt or colcon); then
    ``sys.prefix`` and ``sys.base_prefix``.

    Raises:
        BagError: if none of them has a ``share/<package>/msg`` directory.
    """
    candidates: list[Path] = []
    if os.environ.get("AMENT_PREFIX_PATH"):
        try:
            from ament_index_python.packages import get_package_share_directory

            candidates.append(Path(get_package_share_directory(package)))
        except Exception:  # not in the index (or ament_index_python missing): try the module's prefix
            pass
    try:
        module = importlib.import_module(package)
        origin = Path(module.__file__ or next(iter(module.__path__))).resolve()
        candidates += [parent / "share" / package for parent in origin.parents]
    except (ImportError, StopIteration, TypeError):
        pass
    candidates += [Path(prefix) / "share" / package for prefix in (sys.prefix, sys.base_prefix)]
    for candidate in candidates:
        if (candidate / "msg").is_dir():
            return candidate
    raise BagError(f"no share/{package}/msg directory found (looked in the ament index, next to the {package}"
                   " Python package and under the interpreter's prefix)")


@lru_cache(maxsize=None)
def _msg_text(package: str, name: str) -> str:
    path = share_directory(package) / "msg" / f"{name}.msg"
    try:
        return path.read_text(encoding="utf-8")
    except OSError as error:
        raise BagError(f"definition of {package}/msg/{name} not readable: {error}") from None


def _dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text, sorted (``std::set`` order), as written in it."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match[1]
        if field_type in _PRIMITIVE_TYPES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


@lru_cache(maxsize=None)
def message_definition(name: str) -> str:
    """The complete ``ros2msg`` definition of ``pkg/msg/Type``, as rosbag2 builds it.

    The type's ``.msg`` text first, then each dependency not seen yet, depth
    first in sorted order: a newline, 80 ``=``, ``MSG: <type as written in the
    field>``, its ``.msg`` text (comments kept). See rosbag2's
    ``docs/message_definition_encoding.md``.

    Raises:
        BagError: if a ``.msg`` file of the type or of a dependency is missing.
    """
    seen: set[str] = set()

    def text_of(type_name_: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"definition of {name} nests deeper than {_MAX_DEPTH} levels")
        match = _TYPE_NAME.match(type_name_)
        if match is None:
            raise BagError(f"message type {type_name_!r} (in the definition of {name}) is not pkg/msg/Type")
        text = _msg_text(match[1], match[2])
        result = [text]
        for dependency in _dependencies(text, match[1]):
            if dependency not in seen:
                seen.add(dependency)
                result += ["\n", DELIMITER, f"MSG: {dependency}\n", text_of(dependency, depth - 1)]
        return "".join(result)

    return text_of(name, _MAX_DEPTH)


@lru_cache(maxsize=None)
def type_hash(name: str) -> str:
    """The ``RIHS01_...`` type hash of ``pkg/msg/Type`` from its ``.json`` description; "" if not there."""
    match = _TYPE_NAME.match(name)
    if match is None:
        return ""
    try:
        description = json.loads((share_directory(match[1]) / "msg" / f"{match[2]}.json").read_text())
    except (OSError, ValueError, BagError):
        return ""
    full = f"{match[1]}/msg/{match[2]}"
    return next((h["hash_string"] for h in description.get("type_hashes", []) if h.get("type_name") == full), "")


# --------------------------------------------------------------------- QoS
def _duration(nanoseconds: int) -> dict[str, int]:
    return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """One QoS profile as rosbag2 (metadata version 9) serializes it: policy names, durations as sec/nsec."""
    return {
        "history": qos.history.name.lower(),
        "depth": int(qos.depth),
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": _duration(qos.deadline.nanoseconds),
        "lifespan": _duration(qos.lifespan.nanoseconds),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": _duration(qos.liveliness_lease_duration.nanoseconds),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles: Iterable[QoSProfile]) -> str:
    """The ``offered_qos_profiles`` channel metadata: a YAML sequence of :func:`qos_to_dict` ("" for none)."""
    items = [qos_to_dict(p) for p in profiles]
    return yaml.safe_dump(items, sort_keys=False, default_flow_style=False) if items else ""


# -------------------------------------------------------------------- writer
@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: tuple[QoSProfile, ...]
    count: int = 0


class BagWriter:
    """One ROS 2 bag as a single MCAP file (see the module docstring).

    Topics are registered first (:meth:`add_topic`), then messages written in
    any order (:meth:`write` for CDR bytes, :meth:`write_message` for a
    message object); :meth:`close` (or leaving the ``with`` block) writes the
    rosbag2 metadata and the MCAP summary. Times are ns since the epoch (or of
    the simulated clock).

    Args:
        path: The ``.mcap`` file (its directory must exist).
        ros_distro: Written in the metadata (default: ``ROS_DISTRO``, else jazzy).
        compression: ``zstd`` (default), ``lz4`` or ``none`` chunk compression
            (rosbag2 and Foxglove read all three).

    Raises:
        ImportError: if the ``mcap`` package is missing.
        OSError: if the file cannot be created.
    """

    def __init__(self, path: str | os.PathLike, ros_distro: str | None = None, compression: str = "zstd") -> None:
        from mcap import __version__ as mcap_version
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.ros_distro = ros_distro or os.environ.get("ROS_DISTRO") or DEFAULT_ROS_DISTRO
        self._file = open(self.path, "wb")
        try:
            self._mcap = Writer(self._file, compression=CompressionType[compression.upper()])
            self._mcap.start(profile=PROFILE, library=f"lipm_mpc_ros bag writer; mcap-python {mcap_version}")
        except BaseException:
            self._file.close()
            raise
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._start: int | None = None
        self._end: int | None = None
        self.closed = False

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def topics(self) -> dict[str, str]:
        """Registered topic → type name."""
        return {name: topic.type for name, topic in self._topics.items()}

    def has_topic(self, topic: str) -> bool:
        """Whether ``topic`` is registered."""
        return topic in self._topics

    def message_count(self, topic: str) -> int:
        """Messages written on ``topic`` so far."""
        return self._topics[topic].count

    def add_topic(self, topic: str, msg_type: type | str, qos: QoSProfile | Sequence[QoSProfile] = ()) -> None:
        """Register ``topic`` (a channel) with its type and the QoS its publishers offer.

        Registering a topic again with the same type is a no-op.

        Raises:
            BagError: for another type on a known topic, a type without
                definition, or a closed bag.
        """
        if self.closed:
            raise BagError(f"bag {self.path} is closed")
        name = msg_type if isinstance(msg_type, str) else type_name(msg_type)
        known = self._topics.get(topic)
        if known is not None:
            if known.type != name:
                raise BagError(f"topic {topic!r} is registered as {known.type}, not {name}")
            return
        schema_id = self._schemas.get(name)
        if schema_id is None:
            schema_id = self._mcap.register_schema(name, SCHEMA_ENCODING, message_definition(name).encode())
            self._schemas[name] = schema_id
        profiles = (qos,) if isinstance(qos, QoSProfile) else tuple(qos)
        channel_id = self._mcap.register_channel(topic, MESSAGE_ENCODING, schema_id, {
            "offered_qos_profiles": qos_profiles_yaml(profiles),
            "topic_type_hash": type_hash(name),
        })
        self._topics[topic] = _Topic(topic, name, channel_id, profiles)

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Write the CDR bytes of one message of ``topic``, received at ``log_time`` ns (sent at ``publish_time``).

        Raises:
            BagError: if the topic is not registered, the bag is closed or a time is negative.
        """
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"topic {topic!r} is not registered")
        if self.closed:
            raise BagError(f"bag {self.path} is closed")
        log_time = int(log_time)
        publish_time = log_time if publish_time is None else int(publish_time)
        if log_time < 0 or publish_time < 0:
            raise BagError(f"negative time ({log_time} ns, {publish_time} ns) on {topic!r}: bag times are unsigned")
        self._mcap.add_message(entry.channel_id, log_time, bytes(data), publish_time, sequence=entry.count)
        entry.count += 1
        self._start = log_time if self._start is None else min(self._start, log_time)
        self._end = log_time if self._end is None else max(self._end, log_time)

    def write_message(self, topic: str, msg: Any, log_time: int, publish_time: int | None = None) -> None:
        """Serialize ``msg`` (CDR) and :meth:`write` it; registers ``topic`` with reliable QoS if new."""
        if topic not in self._topics:
            self.add_topic(topic, type(msg), QoSProfile(depth=10))  # rclpy's default publisher QoS
        self.write(topic, serialize_message(msg), log_time, publish_time)

    def metadata(self) -> dict[str, Any]:
        """What rosbag2 Jazzy stores as ``serialized_metadata``: its ``metadata.yaml`` without the top-level key."""
        start = self._start or 0
        duration = (self._end or 0) - start
        total = sum(t.count for t in self._topics.values())
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [{
                "topic_metadata": {
                    "name": t.name, "type": t.type, "serialization_format": MESSAGE_ENCODING,
                    "offered_qos_profiles": [qos_to_dict(q) for q in t.qos],
                    "type_description_hash": type_hash(t.type),
                },
                "message_count": t.count,
            } for t in self._topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [{"path": self.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": {},
            "ros_distro": self.ros_distro,
        }

    def close(self) -> None:
        """Write the rosbag2 metadata record and the summary, and close the file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._mcap.add_metadata("rosbag2", {
                "serialized_metadata": yaml.safe_dump(self.metadata(), sort_keys=False, default_flow_style=False)})
            self._mcap.finish()
        finally:
            self._file.close()
