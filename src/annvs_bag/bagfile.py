"""rosbag2-style MCAP bags without ROS: write (as rosbag2 Jazzy does), read, summarise, reindex.

A bag is a directory holding ``metadata.yaml`` (rosbag2 version 9) and ``<name>_0.mcap``:
profile ``ros2``, schemas ``ros2msg`` with the full definition, messages ``cdr``, channel
metadata ``offered_qos_profiles`` / ``topic_type_hash``, and a ``rosbag2`` metadata record
with the serialized bag metadata, so ``ros2 bag``, Foxglove and ``rosbags`` open it. Chunks are
LZ4-compressed (the ``zstandard`` module mcap needs for zstd is not installed).

Reading is a linear scan that stops cleanly at a truncated tail (a recorder killed with SIGKILL
leaves every complete chunk readable) and raises ``BagError`` on anything else that is wrong.
"""

from __future__ import annotations

import os
import re
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap import __version__ as mcap_version
from mcap.exceptions import McapError
from mcap.records import Channel, McapRecord, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

METADATA_FILE = "metadata.yaml"
ROS_DISTRO = "jazzy"
COMPRESSION = {"lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_MAGIC = b"\x89MCAP0\r\n"


class BagError(RuntimeError):
    """A bag that cannot be read: missing, not MCAP, or corrupted."""


@dataclass
class TopicInfo:
    """One topic of a bag."""

    name: str
    type: str
    count: int = 0
    qos: list[dict] = field(default_factory=list)
    type_hash: str = ""
    first: int | None = None  # log time of the first / last message, ns
    last: int | None = None


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: serialized CDR and its two times (ns)."""

    topic: str
    type: str
    log_time: int
    publish_time: int
    data: bytes


class BagWriter:
    """Write a rosbag2 directory: call ``add_topic`` once per topic, ``write``, then ``close``."""

    def __init__(
        self,
        directory: str | os.PathLike,
        chunk_size: int = 1 << 20,
        compression: str = "lz4",
    ):
        self.dir = Path(directory)
        if self.dir.exists() and any(self.dir.iterdir()):
            raise FileExistsError(f"bag directory {self.dir} exists and is not empty")
        self.dir.mkdir(parents=True, exist_ok=True)
        self.file_name = f"{self.dir.name}_0.mcap"
        self._stream = open(self.dir / self.file_name, "wb")  # noqa: SIM115 (closed in close())
        self._mcap = Writer(
            self._stream, chunk_size=chunk_size, compression=COMPRESSION[compression]
        )
        self._mcap.start(profile="ros2", library=f"annvs-record; mcap-python {mcap_version}")
        self.topics: dict[str, TopicInfo] = {}
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.closed = False
        self._write_metadata_file()

    def add_topic(
        self, name: str, type_name: str, definition: str, qos: list[dict], type_hash: str = ""
    ) -> None:
        """Register a topic (its schema once per type) before writing its messages."""
        if name in self.topics:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._mcap.register_schema(
                type_name, "ros2msg", definition.encode()
            )
        self._channels[name] = self._mcap.register_channel(
            name, "cdr", self._schemas[type_name],
            {"offered_qos_profiles": _qos_yaml(qos), "topic_type_hash": type_hash},
        )
        self.topics[name] = TopicInfo(name, type_name, qos=qos, type_hash=type_hash)
        self._write_metadata_file()

    def write(
        self, topic: str, data: bytes, log_time: int, publish_time: int | None = None
    ) -> None:
        """Append one serialized message (times in ns)."""
        info = self.topics[topic]
        info.count += 1
        info.first = log_time if info.first is None else min(info.first, log_time)
        info.last = log_time if info.last is None else max(info.last, log_time)
        self._mcap.add_message(
            self._channels[topic], log_time, data,
            log_time if publish_time is None else publish_time, info.count - 1,
        )

    def flush(self) -> None:
        """Finish the current chunk and hand it to the OS (what survives a SIGKILL)."""
        if not self.closed:
            self._mcap.flush()

    def close(self) -> dict[str, int]:
        """Finish the MCAP (summary, ``rosbag2`` record) and metadata.yaml; counts per topic."""
        if not self.closed:
            info = self.metadata()
            self._mcap.add_metadata(
                "rosbag2", {"serialized_metadata": _yaml(info)}
            )
            self._mcap.finish()
            self._stream.close()
            self.closed = True
            self._write_metadata_file()
        return {t.name: t.count for t in self.topics.values()}

    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping of rosbag2 version 9."""
        return bag_metadata(self.file_name, self.topics.values())

    def _write_metadata_file(self) -> None:
        tmp = self.dir / (METADATA_FILE + ".tmp")
        tmp.write_text(
            _yaml({"rosbag2_bagfile_information": self.metadata()})
        )
        tmp.replace(self.dir / METADATA_FILE)


def bag_metadata(file_name: str, topics: Iterable[TopicInfo]) -> dict:
    """rosbag2 version 9 metadata for one MCAP file holding ``topics``."""
    topics = list(topics)
    firsts = [t.first for t in topics if t.first is not None]
    lasts = [t.last for t in topics if t.last is not None]
    start = min(firsts) if firsts else 0
    duration = max(lasts) - start if lasts else 0
    count = sum(t.count for t in topics)
    return {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": t.qos,
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": None,
        "ros_distro": ROS_DISTRO,
    }


class _Dumper(yaml.SafeDumper):
    def ignore_aliases(self, data: object) -> bool:  # plain YAML, no &anchors, for yaml-cpp
        return True


def _yaml(data: object) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False)


def _qos_yaml(qos: list[dict]) -> str:
    return _yaml(qos) if qos else ""


def counts(directory: str | os.PathLike) -> dict[str, int]:
    """Messages per topic of a finished bag directory, from its metadata.yaml."""
    meta = Path(directory) / METADATA_FILE
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        return {t["topic_metadata"]["name"]: int(t["message_count"])
                for t in info["topics_with_message_count"]}
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as err:
        raise BagError(f"{meta}: cannot read the message counts ({_one_line(err)})") from None


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


def is_regex(text: str) -> bool:
    """True if ``text`` compiles as a regular expression (a topic filter)."""
    try:
        re.compile(text)
    except re.error:
        return False
    return True


def mcap_file(path: str | os.PathLike) -> Path:
    """The MCAP file of a bag given as a rosbag2 directory or as the file itself."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_file():
        return path
    meta = path / METADATA_FILE
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            files = [path / f for f in info["relative_file_paths"]]
        except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as err:
            raise BagError(f"{meta}: not rosbag2 metadata ({_one_line(err)})") from None
        if len(files) == 1 and files[0].is_file():
            return files[0]
    found = sorted(path.glob("*.mcap"))
    if len(found) != 1:
        raise BagError(f"{path}: expected one .mcap file, found {len(found)}")
    return found[0]


class BagReader:
    """Read a bag linearly; a truncated tail ends the scan and sets ``truncated``."""

    def __init__(self, path: str | os.PathLike):
        self.file = mcap_file(path)
        try:
            with open(self.file, "rb") as f:
                magic = f.read(8)
        except OSError as err:
            raise BagError(f"{self.file}: cannot open ({err.strerror})") from None
        if magic != _MAGIC:
            raise BagError(f"{self.file}: not an MCAP file (bad magic)")
        self.truncated = False
        self.topics: dict[str, TopicInfo] = {}
        self.definitions: dict[str, str] = {}

    def messages(
        self, topics: Iterable[str] | None = None, start: int | None = None
    ) -> Iterator[BagMessage]:
        """Messages in file order, optionally only ``topics`` and log times >= ``start`` (ns)."""
        wanted = None if topics is None else set(topics)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in self._records():
            if isinstance(record, Schema):
                schemas[record.id] = record
                self.definitions[record.name] = record.data.decode(errors="replace")
            elif isinstance(record, Channel):
                channels[record.id] = record
                if record.topic not in self.topics:
                    self.topics[record.topic] = _topic_info(record, schemas)
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise BagError(f"{self.file}: message on unknown channel")
                if wanted is not None and channel.topic not in wanted:
                    continue
                if start is not None and record.log_time < start:
                    continue
                yield BagMessage(
                    channel.topic, self.topics[channel.topic].type,
                    record.log_time, record.publish_time, record.data,
                )

    def _records(self) -> Iterator[McapRecord]:
        """The file's MCAP records in order, CRCs checked: a record cut short by the end of the
        file ends them and sets ``truncated``; any other unreadable record is a BagError."""
        self.truncated = False
        size = self.file.stat().st_size
        with open(self.file, "rb") as f:
            records = StreamReader(f, validate_crcs=True, record_size_limit=1 << 30).records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    return
                except (McapError, ValueError, RuntimeError, struct.error) as err:
                    if f.tell() >= size:  # the last record is cut short: a truncated file
                        self.truncated = True
                        return
                    raise BagError(
                        f"{self.file}: corrupted at byte {f.tell()} of {size}: "
                        f"{type(err).__name__} {err}"
                    ) from None
                yield record

    def scan(self) -> dict[str, TopicInfo]:
        """Read every message once; topics with counts, first and last log times."""
        for t in self.topics.values():
            t.count, t.first, t.last = 0, None, None
        for m in self.messages():
            t = self.topics[m.topic]
            t.count += 1
            t.first = m.log_time if t.first is None else min(t.first, m.log_time)
            t.last = m.log_time if t.last is None else max(t.last, m.log_time)
        return self.topics


def _topic_info(channel: Channel, schemas: dict[int, Schema]) -> TopicInfo:
    schema = schemas.get(channel.schema_id)
    try:
        qos = yaml.safe_load(channel.metadata.get("offered_qos_profiles") or "[]") or []
    except yaml.YAMLError:
        qos = []
    return TopicInfo(
        channel.topic, schema.name if schema else "", qos=qos,
        type_hash=channel.metadata.get("topic_type_hash", ""),
    )


def reindex(path: str | os.PathLike, out: str | os.PathLike) -> dict[str, int]:
    """Copy the readable part of a (possibly truncated) bag into a new, finished bag ``out``."""
    reader = BagReader(path)
    writer = BagWriter(out)
    for m in reader.messages():
        if m.topic not in writer.topics:
            t = reader.topics[m.topic]
            writer.add_topic(t.name, t.type, reader.definitions[t.type], t.qos, t.type_hash)
        writer.write(m.topic, m.data, m.log_time, m.publish_time)
    return writer.close()
