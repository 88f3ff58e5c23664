"""Property-based tests (hypothesis): message conversions, the CDR header-stamp parser, and bag
writer -> reader round trips, also cut at any byte."""

from __future__ import annotations

import struct
import tempfile
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from annvs_bag.bagfile import BagError, BagReader, BagWriter
from annvs_msgs_py import cdr, convert
from annvs_msgs_py.status import Status, StatusCode
from annvs_msgs_py.topics import JOINT_NAMES
from annvs_msgs_py.viz import point_cloud_values, to_point_cloud

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
bad = st.sampled_from([float("nan"), float("inf"), -float("inf")])
six = st.lists(finite, min_size=6, max_size=6)


@SETTINGS
@given(q=six, qd=six, tau=six, order=st.permutations(range(6)),
       t=st.floats(0, 1e6, allow_nan=False))
def test_joint_state_round_trip_in_any_joint_order(q, qd, tau, order, t):
    msg = convert.to_joint_state(q, qd, tau, t)
    msg.name = [msg.name[i] for i in order]
    for field in ("position", "velocity", "effort"):
        setattr(msg, field, [getattr(msg, field)[i] for i in order])
    for field, want in (("position", q), ("velocity", qd), ("effort", tau)):
        np.testing.assert_array_equal(convert.from_joint_state(msg, field), want)
    assert abs(convert.from_stamp(msg.header.stamp) - t) <= 1e-9 + 1e-15 * t


@SETTINGS
@given(q=six, where=st.integers(0, 5), value=bad, n=st.integers(0, 12))
def test_joint_state_rejects_non_finite_and_wrong_lengths(q, where, value, n):
    msg = convert.to_joint_state(q)
    msg.position = q[:where] + [value] + q[where + 1:]
    with pytest.raises(ValueError, match="non-finite"):
        convert.from_joint_state(msg)
    msg.position = [0.0] * n
    if n != len(JOINT_NAMES):
        with pytest.raises(ValueError, match=f"{n} values for 6 names"):
            convert.from_joint_state(msg)
    with pytest.raises(ValueError, match="values for 6 joints"):
        convert.to_joint_state([0.0] * (n if n != 6 else 7))


quaternions = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 0.1)


@SETTINGS
@given(xyzw=quaternions, p=st.lists(st.floats(-100, 100, allow_nan=False), min_size=3,
                                     max_size=3))
def test_pose_round_trip(xyzw, p):
    x, y, z, w = np.array(xyzw) / np.linalg.norm(xyzw)
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = p
    msg = convert.to_pose_stamped(T, "world", 1.0)
    assert msg.pose.orientation.w >= 0
    np.testing.assert_allclose(convert.from_pose_stamped(msg), T, atol=1e-9)


@SETTINGS
@given(scale=st.one_of(st.floats(0, 0.99), st.floats(1.01, 10)), value=bad,
       field=st.sampled_from(["x", "y", "z"]))
def test_pose_rejects_non_unit_quaternions_and_non_finite(scale, value, field):
    msg = convert.to_pose_stamped(np.eye(4), "world")
    msg.pose.orientation.w = scale
    with pytest.raises(ValueError, match="quaternion norm"):
        convert.from_pose_stamped(msg)
    msg = convert.to_pose_stamped(np.eye(4), "world")
    setattr(msg.pose.position, field, value)
    with pytest.raises(ValueError, match="non-finite"):
        convert.from_pose_stamped(msg)


float32 = st.floats(-1e4, 1e4, allow_nan=False, width=32)


@SETTINGS
@given(uvz=st.lists(st.tuples(float32, float32, float32), min_size=0, max_size=12),
       value=bad)
def test_features_round_trip_and_rejection(uvz, value):
    a = np.array(uvz, dtype=float).reshape(-1, 3)
    msg = convert.to_polygon(a, "camera_optical", 2.0)
    np.testing.assert_array_equal(convert.from_polygon(msg, len(a)), a)
    with pytest.raises(ValueError, match="points, expected"):
        convert.from_features(msg, len(a) + 1)
    if len(a):
        msg.polygon.points[-1].y = value
        with pytest.raises(ValueError, match="non-finite"):
            convert.from_features(msg)
    with pytest.raises(ValueError, match="Nx3"):
        convert.to_polygon(np.zeros((len(a), 2)), "camera_optical")


@SETTINGS
@given(shape=st.lists(st.integers(1, 4), min_size=1, max_size=3), data=st.data())
def test_multiarray_round_trip_and_malformed_layouts(shape, data):
    n = int(np.prod(shape))
    M = np.array(data.draw(st.lists(finite, min_size=n, max_size=n))).reshape(shape)
    msg = convert.to_multiarray(M)
    np.testing.assert_array_equal(convert.from_multiarray(msg, tuple(shape)), M)
    msg.data = list(msg.data) + [0.0]
    with pytest.raises(ValueError, match="values for layout"):
        convert.from_multiarray(msg)
    msg.data = list(msg.data)[:-1]
    with pytest.raises(ValueError, match="shape"):
        convert.from_multiarray(msg, (*shape, 2))


@SETTINGS
@given(sec=st.integers(0, 2**31 - 1), nsec=st.integers(0, 999_999_999),
       frame=st.text(max_size=20))
def test_header_stamp_of_a_serialized_message(sec, nsec, frame):
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nsec, frame
    assert cdr.header_stamp_ns(serialize_message(msg)) == sec * 1_000_000_000 + nsec
    big = b"\x00\x00\x00\x00" + struct.pack(">iI", sec, nsec) + b"\x00" * 4  # big-endian CDR
    assert cdr.header_stamp_ns(big) == sec * 1_000_000_000 + nsec


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=64))
def test_header_stamp_of_any_bytes_is_none_or_a_time(data):
    ns = cdr.header_stamp_ns(data)
    assert ns is None or (isinstance(ns, int) and ns >= 0)
    if len(data) < 12:
        assert ns is None


messages = st.lists(st.tuples(st.integers(0, 2), st.binary(max_size=300),
                              st.integers(0, 2**62)), max_size=40)


def _write(directory: Path, msgs, compression: str) -> list[tuple[str, bytes, int]]:
    writer = BagWriter(directory, chunk_size=1024, compression=compression)
    for k in range(3):
        writer.add_topic(f"/t{k}", "std_msgs/msg/String", "string data\n", [])
    written = []
    for k, payload, t in msgs:
        writer.write(f"/t{k}", payload, t, t + 1)
        written.append((f"/t{k}", payload, t))
    writer.close()
    return written


@settings(max_examples=40, deadline=None)
@given(msgs=messages, compression=st.sampled_from(["lz4", "none"]), cut=st.floats(0, 1))
def test_bag_round_trip_and_a_cut_at_any_byte_reads_a_prefix(msgs, compression, cut):
    with tempfile.TemporaryDirectory() as tmp:
        written = _write(Path(tmp) / "bag", msgs, compression)
        reader = BagReader(Path(tmp) / "bag")
        got = [(m.topic, m.data, m.log_time) for m in reader.messages()]
        assert got == written and not reader.truncated
        assert all(m.publish_time == m.log_time + 1 for m in reader.messages())
        mcap = reader.file.read_bytes()
        cut_at = int(cut * len(mcap))
        short = Path(tmp) / "short.mcap"
        short.write_bytes(mcap[:cut_at])
        if cut_at < 8:  # not even the magic
            with pytest.raises(BagError, match="not an MCAP file"):
                BagReader(short)
            return
        cut_reader = BagReader(short)
        part = [(m.topic, m.data, m.log_time) for m in cut_reader.messages()]  # never raises
        assert part == written[:len(part)]
        assert cut_reader.truncated == (cut_at < len(mcap))


@settings(max_examples=100, deadline=None)
@given(streams=st.lists(st.lists(st.booleans(), max_size=60), min_size=1, max_size=3),
       data=st.data())
def test_sequence_gaps_count_what_was_never_received(streams, data):
    from annvs_bag.record import SequenceGaps

    queues, missing = [], 0
    for kept in streams:  # publisher k sends 1, 2, 3, ...; the first arrives, some others not
        got = [1 + i for i, keep in enumerate([True, *kept]) if keep]
        queues.append(got)
        missing += (got[-1] - got[0] + 1 - len(got)) if got else 0
    gaps = SequenceGaps()
    while any(queues):  # the publishers' streams interleaved in any order, each in order
        k = data.draw(st.sampled_from([i for i, q in enumerate(queues) if q]))
        gaps.add(queues[k].pop(0))
    if len(streams) == 1:
        assert gaps.dropped == missing
    else:  # no publisher id: which stream a number continues is a guess, never an overcount
        assert 0 <= gaps.dropped <= missing


@SETTINGS
@given(sec=st.integers(-2**31, 2**31 - 1), nsec=st.integers(0, 999_999_999),
       frame=st.text(max_size=80), cut=st.integers(0, 200))
def test_cdr_header_of_a_serialized_command_and_of_any_truncation(sec, nsec, frame, cut):
    msg = convert.to_joint_state([0.0] * 6, [0.1] * 6, [0.0] * 6)
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nsec, frame
    raw = serialize_message(msg)
    frame = deserialize_message(raw, JointState).header.frame_id  # a NUL ends a CDR string
    if len(frame.encode()) <= 256:
        assert cdr.read_header(raw)[:2] == (convert.from_stamp(msg.header.stamp), frame)
    else:
        with pytest.raises(ValueError):
            cdr.read_header(raw)
    head = 16 + len(frame.encode()) + 1  # the header ends with the frame_id's NUL
    if cut < head:  # a truncated header is refused, never misread
        with pytest.raises(ValueError):
            cdr.read_header(raw[:cut])


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=64))
def test_cdr_header_of_any_bytes_is_a_header_or_value_error(data):
    try:
        stamp, frame, end = cdr.read_header(data)
    except ValueError:
        return
    assert isinstance(frame, str) and len(data) >= end == 16 + len(frame.encode()) + 1
    assert isinstance(stamp, float)


features_uvz = st.lists(st.tuples(finite, finite, finite), min_size=0, max_size=12)


@SETTINGS
@given(uvz=features_uvz, sec=st.integers(0, 2**31 - 1), nsec=st.integers(0, 999_999_999),
       frame=st.text(max_size=40).filter(lambda f: "\0" not in f), cut=st.integers(0, 200))
def test_features_read_from_cdr_as_rclpy_decodes_them_and_any_truncation_refused(
        uvz, sec, nsec, frame, cut):
    msg = convert.to_polygon(np.array(uvz, dtype=float).reshape(-1, 3), frame)
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    raw = serialize_message(msg)
    decoded = deserialize_message(raw, PolygonStamped)
    got, stamp = convert.features_from_cdr(raw, len(uvz))
    want = convert.from_features(decoded, len(uvz))
    for field in ("uv", "depth", "visible"):
        np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
    assert stamp == convert.from_stamp(decoded.header.stamp)
    if cut < len(raw):  # a message cut anywhere is refused, never misread
        with pytest.raises(ValueError):
            convert.features_from_cdr(raw[:cut])
    with pytest.raises(ValueError, match="points"):  # the count is checked
        convert.features_from_cdr(raw, len(uvz) + 1)


@SETTINGS
@given(uvz=features_uvz.filter(len), i=st.integers(0, 100), value=bad)
def test_features_from_cdr_refuse_non_finite_points(uvz, i, value):
    msg = convert.to_polygon(np.array(uvz, dtype=float).reshape(-1, 3), "camera")
    i %= 3 * len(uvz)
    setattr(msg.polygon.points[i // 3], "xyz"[i % 3], value)
    raw = serialize_message(msg)
    with pytest.raises(ValueError, match="non-finite"):
        convert.features_from_cdr(raw)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=160))
def test_features_from_cdr_of_any_bytes_are_features_or_value_error(data):
    try:
        f, stamp = convert.features_from_cdr(data)
    except ValueError:
        return
    assert f.uv.shape == (2, f.depth.size) and np.all(np.isfinite(f.uv)) and stamp >= -2**31


@SETTINGS
@given(q=six | st.none(), qd=six | st.none(), tau=six | st.none(),
       t=st.floats(0, 1e6, allow_nan=False),
       frame=st.text(max_size=60).filter(lambda f: "\0" not in f))
def test_joint_state_cdr_decodes_to_the_message_of_to_joint_state(q, qd, tau, t, frame):
    want = convert.to_joint_state(q, qd, tau, t)
    want.header.frame_id = frame
    assert deserialize_message(convert.joint_state_cdr(q, qd, tau, t, frame), JointState) == want


@SETTINGS
@given(q=six, i=st.integers(0, 5), value=bad)
def test_joint_state_cdr_refuses_non_finite_values(q, i, value):
    q[i] = value
    with pytest.raises(ValueError, match="non-finite"):
        convert.joint_state_cdr(q, [0.0] * 6, [0.0] * 6)


def _read_both(raw: bytes, field: str) -> tuple:
    """(joint_state_from_cdr, from_joint_state of rclpy's decoding): each a result or the
    ValueError's type."""
    out = []
    for read in (lambda: convert.joint_state_from_cdr(raw, field),
                 lambda: (convert.from_joint_state(deserialize_message(raw, JointState), field),
                          convert.from_stamp(deserialize_message(raw, JointState).header.stamp))):
        try:
            out.append(read())
        except ValueError as err:
            out.append(str(err))
    return tuple(out)


names_st = st.lists(st.sampled_from([*JOINT_NAMES, "wrist", "jöint7"]), min_size=0, max_size=8)
values_st = st.lists(finite | bad, min_size=0, max_size=8)


@settings(max_examples=200, deadline=None)
@given(names=names_st | st.permutations(JOINT_NAMES).map(list), q=values_st, qd=values_st,
       tau=values_st, field=st.sampled_from(["position", "velocity", "effort"]),
       sec=st.integers(0, 2**31 - 1), nsec=st.integers(0, 999_999_999),
       frame=st.text(max_size=40).filter(lambda f: "\0" not in f), cut=st.integers(0, 400))
def test_joint_state_read_from_cdr_as_rclpy_decodes_it_and_any_truncation_refused(
        names, q, qd, tau, field, sec, nsec, frame, cut):
    msg = JointState(name=names, position=q, velocity=qd, effort=tau)
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    msg.header.frame_id = frame
    raw = serialize_message(msg)
    got, want = _read_both(raw, field)
    if isinstance(want, str):  # the same checks, the same message
        assert got == want
    else:
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1] == want[1]
    end = _joint_state_size(frame, names, q, qd, tau)  # rclpy may leave bytes after it
    exact, _ = _read_both(raw[:end], field)
    if isinstance(got, str):
        assert exact == got
    else:
        np.testing.assert_array_equal(exact[0], got[0])
    if cut < end:  # cut inside the message: refused, never misread
        with pytest.raises(ValueError):
            convert.joint_state_from_cdr(raw[:cut], field)


def _joint_state_size(frame: str, names: list, *fields: list) -> int:
    """The bytes of a serialised JointState up to its last field's end (CDR, as rclpy)."""
    buf = bytearray(cdr.CDR_LE + bytes(8))
    cdr.write_string(buf, frame)
    cdr.pad(buf, 4)
    buf.extend(bytes(4))
    for name in names:
        cdr.write_string(buf, name)
    for values in fields:
        cdr.pad(buf, 4)
        buf.extend(bytes(4))
        if values:
            cdr.pad(buf, 8)
            buf.extend(bytes(8 * len(values)))
    return len(buf)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=240))
def test_joint_state_from_cdr_of_any_bytes_is_an_array_or_value_error(data):
    try:
        q, stamp = convert.joint_state_from_cdr(data)
    except ValueError:
        return
    assert q.shape == (6,) and np.isfinite(q).all() and stamp >= -2**31


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.exp3(rng.normal(size=3))
    T[:3, 3] = rng.normal(size=3)
    return T


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), stamps=st.lists(st.floats(0, 1e6, allow_nan=False),
                                                        min_size=3, max_size=3))
def test_serialized_messages_decode_to_the_messages_built_the_slow_way(seed, stamps):
    """The camera's streams as ``convert.Serialized`` fills them: as long as rclpy's
    serialisation of the message ``build`` makes, and decoding to that message, for any values
    and stamps, a new number of points included. (Not byte for byte: rclpy leaves the padding
    bytes as they were in memory, so two serialisations of one message can differ there.)"""
    rng = np.random.default_rng(seed)
    K = np.array([[rng.uniform(100, 2000), 0, 320], [0, rng.uniform(100, 2000), 240], [0, 0, 1]])
    cases = {  # name: (values, message) of a random draw, n points where a count varies
        "pose": lambda n: (lambda T: (convert.pose_values(T),
                                      lambda t: convert.to_pose_stamped(T, "world", t)))(
            _random_pose(rng)),
        "polygon": lambda n: (lambda P: (convert.polygon_values(P),
                                         lambda t: convert.to_polygon(P, "camera", t)))(
            rng.normal(0, 300, (n, 3))),
        "matrix": lambda n: (lambda M: (convert.multiarray_values(M),
                                        lambda t: convert.to_multiarray(M, ["rows", "cols"])))(
            rng.normal(size=(3, 3))),
        "camera info": lambda n: (b"", lambda t: convert.to_camera_info(K, (640, 480),
                                                                         "camera", t)),
        "points": lambda n: (lambda P: (point_cloud_values(P),
                                        lambda t: to_point_cloud(P, "camera", t)))(
            np.where(rng.uniform(size=(3, n)) < 0.1, np.nan, rng.normal(size=(3, n)))),
    }
    for name, draw in cases.items():
        serialized = convert.Serialized()
        stamped = name != "matrix"
        for n, t in zip((8, 8, 5), stamps, strict=True):
            values, build = draw(n)
            raw = serialized(lambda build=build, t=t: build(t), values, t if stamped else None)
            want = build(t)
            assert len(raw) == len(serialize_message(want)), name
            assert deserialize_message(raw, type(want)) == want, name


def test_a_template_refuses_values_of_another_length_and_a_stamp_without_a_header():
    template = cdr.Template(serialize_message(convert.to_pose_stamped(np.eye(4), "world")), 56)
    with pytest.raises(ValueError, match="48 bytes of values for a layout of 56"):
        template.fill(bytes(48), 1.0)
    bare = cdr.Template(serialize_message(convert.to_multiarray(np.eye(3))), 72, stamped=False)
    with pytest.raises(ValueError, match="without a header"):
        bare.fill(bytes(72), 1.0)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), t=st.floats(0, 1e6, allow_nan=False),
       frame=st.text(max_size=60).filter(lambda f: "\0" not in f))
def test_pose_stamped_from_cdr_reads_what_rclpy_decodes(seed, t, frame):
    msg = convert.to_pose_stamped(_random_pose(np.random.default_rng(seed)), frame, t)
    raw = serialize_message(msg)
    T, stamp, frame_id = convert.pose_stamped_from_cdr(raw)
    np.testing.assert_array_equal(T, convert.from_pose_stamped(deserialize_message(raw,
                                                                                    PoseStamped)))
    assert (stamp, frame_id) == (convert.from_stamp(msg.header.stamp), frame)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=120))
def test_pose_stamped_from_cdr_of_any_bytes_is_a_pose_or_value_error(data):
    try:
        T, _, _ = convert.pose_stamped_from_cdr(data)
    except ValueError:
        return
    assert np.all(np.isfinite(T)) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))


text = st.text(max_size=40).filter(lambda s: "\0" not in s)


@SETTINGS
@given(code=st.sampled_from(list(StatusCode)), reason=text, name=text, hw=text,
       values=st.dictionaries(text, finite | text | st.integers(-10**6, 10**6), max_size=8),
       t=st.floats(0, 1e6, allow_nan=False))
def test_status_cdr_decodes_to_to_status_and_so_does_the_serialized_servo_state(
        code, reason, name, hw, values, t):
    status = Status(code, reason, values)  # rclpy leaves its padding bytes as they were
    assert deserialize_message(convert.status_cdr(status, name, hw, t), DiagnosticArray) == \
        convert.to_status(status, name, hw, t)
    state = convert.Serialized()
    for s in (Status(StatusCode.SERVOING, "", {"error_px": 3.0}), status):
        raw = state(lambda s=s: convert.to_servo_state(s), convert.servo_state_values(s))
        want = convert.to_servo_state(s)
        assert len(raw) == len(serialize_message(want))
        got = deserialize_message(raw, Float64MultiArray)  # NaN where a status has no value
        assert got.layout == want.layout
        np.testing.assert_array_equal(got.data, want.data)


@SETTINGS
@given(t=st.floats(0, 2**31 - 1, allow_nan=False))
def test_clock_cdr_decodes_to_the_clock_of_its_time(t):
    assert deserialize_message(convert.clock_cdr(t), Clock).clock == convert.to_stamp(t)
