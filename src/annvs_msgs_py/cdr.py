"""CDR, the wire format of ROS 2 messages, read and written with ``struct`` (no rclpy).

Serialised bytes start with a 4-byte encapsulation header (``00 01``: little endian, ``00 00``:
big endian, then two option bytes); alignment counts from the data after it. Here: that header,
aligned offsets and uint32 counts, strings, and the std_msgs/Header (or builtin_interfaces/Time)
that leads a stamped message; ``Template``, a message serialised once and published again with
new trailing values and stamp. ``convert`` reads joint states, poses and features and packs
commands with them, ``tf`` packs TF, the camera publishes its frames through ``Template``, the
recorder and run_all read header stamps.
"""

from __future__ import annotations

import math
import struct

CDR_LE = b"\0\x01\0\0"  # the encapsulation header of little-endian CDR
MAX_FRAME_ID = 256  # bytes: a longer header.frame_id is refused unread


def byte_order(raw: bytes) -> str:
    """``struct``'s byte order of CDR bytes: '<' if their encapsulation says little endian."""
    return "<" if raw[1] == 1 else ">"


def align(at: int, n: int) -> int:
    """The offset ``at`` moved up to a multiple of ``n`` counted from the data's start."""
    return at + -(at - 4) % n


def read_count(raw: bytes, at: int, order: str, short: str) -> tuple[int, int]:
    """(the uint32 at ``at`` 4-aligned: a sequence's length, the offset after it); ValueError
    ``'<size> bytes: <short>'`` if the bytes end before it."""
    at = align(at, 4)
    if len(raw) < at + 4:
        raise ValueError(f"{len(raw)} bytes: {short}")
    return struct.unpack_from(order + "I", raw, at)[0], at + 4


def read_header(raw: bytes, max_frame_id: int = MAX_FRAME_ID) -> tuple[float, str, int]:
    """(stamp s, frame_id, the offset after it) of the std_msgs/Header that leads a message,
    read without decoding the rest: the sim checks a command's identity and age this way before
    paying for its decoding. ValueError on bytes that cannot hold a Header, or a frame_id
    longer than ``max_frame_id`` bytes."""
    if len(raw) < 16 or raw[0] != 0 or raw[1] not in (0, 1):
        raise ValueError(f"{len(raw)} bytes: no CDR header")
    sec, nsec, n = struct.unpack_from(byte_order(raw) + "iII", raw, 4)
    if not 0 < n <= max_frame_id + 1 or len(raw) < 16 + n or raw[15 + n] != 0 \
            or nsec >= 1_000_000_000:
        raise ValueError(f"{len(raw)} bytes: malformed header (frame_id length {n}, "
                         f"nanosec {nsec})")
    try:
        frame_id = raw[16:15 + n].decode()
    except UnicodeDecodeError:
        raise ValueError("header.frame_id is not UTF-8") from None
    return sec + nsec * 1e-9, frame_id, 16 + n


def header_stamp_ns(data: bytes) -> int | None:
    """The stamp (ns, negative ones 0) leading a message whose first field is a std_msgs/Header
    or a builtin_interfaces/Time (a Clock); None for bytes too short or of no CDR byte order.
    Unlike ``read_header`` it never raises: the recorder stamps whatever it records with it."""
    if len(data) < 12 or data[1] not in (0, 1):
        return None
    sec, nsec = struct.unpack_from(byte_order(data) + "iI", data, 4)
    return max(0, sec * 1_000_000_000 + nsec)


def stamp(t: float) -> tuple[int, int]:
    """Seconds (float) -> (sec, nanosec) of a builtin_interfaces/Time."""
    sec = math.floor(t)
    return sec, min(round((t - sec) * 1e9), 999_999_999)


class Template:
    """A message's CDR (little endian) to publish again with other values in its last ``size``
    bytes and, for a message led by a std_msgs/Header, another stamp.

    ``raw`` is the message serialised once (by rclpy): its frame_id, layout and constant fields
    stay as they are, ``fill`` writes the values and the stamp over them. For the messages whose
    varying values all sit at their end: a pose, a polygon of a fixed number of points, a matrix
    of a fixed shape, a point cloud's data and ``is_dense``, a constant CameraInfo's stamp.
    Building and publishing a Python message costs ~25-50 µs, this ~1."""

    def __init__(self, raw: bytes, size: int = 0, stamped: bool = True):
        if len(raw) < (16 if stamped else 4) + size or raw[:2] != CDR_LE[:2]:
            raise ValueError(f"{len(raw)} bytes: not a little-endian message with {size} bytes "
                             "of values" + " after a header" * stamped)
        self.raw, self.size, self.stamped = bytearray(raw), size, stamped

    def fill(self, values: bytes = b"", t: float | None = None) -> bytes:
        """The message with ``values`` as its last ``size`` bytes, stamped ``t`` (s) if given
        (a stamped template's stamp stays the last one given otherwise)."""
        if len(values) != self.size:
            raise ValueError(f"{len(values)} bytes of values for a layout of {self.size}")
        if t is not None:
            if not self.stamped:
                raise ValueError("a stamp for a message without a header")
            struct.pack_into("<iI", self.raw, 4, *stamp(t))
        if self.size:
            self.raw[-self.size:] = values
        return bytes(self.raw)


def pad(buf: bytearray, n: int) -> None:
    """Pad a CDR buffer (starting with its encapsulation header) with zeros to a multiple of
    ``n``."""
    buf.extend(bytes(-(len(buf) - 4) % n))


def write_header(buf: bytearray, t: float, frame_id: str) -> None:
    """Append a std_msgs/Header (4-aligned stamp of time t, s, then ``frame_id``): what
    ``read_header`` reads."""
    pad(buf, 4)
    buf.extend(struct.pack("<iI", *stamp(t)))
    write_string(buf, frame_id)


def write_string(buf: bytearray, text: str) -> None:
    """Append a CDR string (4-aligned length with its NUL, the bytes, the NUL)."""
    b = text.encode() + b"\0"
    pad(buf, 4)
    buf.extend(struct.pack("<I", len(b)) + b)
