"""The CompressedImage CDR reader: rosbags' values and verdicts, only for the upstream schema."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
from logfiles import CAM, times_at, write_mcap_cdr
from mcap.writer import Writer as McapWriter

from logscan.errors import DecodeError
from logscan.logs import cdr_image, open_log
from logscan.logs.typestore import ros2_typestore

TYPE = "sensor_msgs/msg/CompressedImage"
SEP = "\n" + "=" * 80 + "\n"
#: The definitions as ROS 2 Humble ships them (comments and blank lines included), as a
#: rosbag2 MCAP storage writes them.
UPSTREAM = (
    "# This message contains a compressed image.\n\n"
    "std_msgs/Header header # Header timestamp should be acquisition time of image\n"
    "                             # Header frame_id should be optical frame of camera\n\n"
    "string format                # Specifies the format of the data\n"
    "                             #   Acceptable values: jpeg, png, tiff\n\n"
    "uint8[] data                 # Compressed image buffer\n"
    f"{SEP}MSG: std_msgs/Header\n"
    "# Standard metadata for higher-level stamped data types.\n\n"
    "# Two-integer timestamp that is expressed as seconds and nanoseconds.\n"
    "builtin_interfaces/Time stamp\n\n"
    "# Transform frame with which this data is associated.\n"
    "string frame_id\n"
    f"{SEP}MSG: builtin_interfaces/Time\n"
    "# The seconds component, valid over all int32 values.\n"
    "int32 sec\n\n"
    "# The nanoseconds component, valid in the range [0, 10e9).\n"
    "uint32 nanosec\n"
)


def _view(msg: object) -> tuple[object, ...]:
    m: object = msg
    return (
        m.header.stamp.sec,  # type: ignore[attr-defined]
        m.header.stamp.nanosec,  # type: ignore[attr-defined]
        m.header.frame_id,  # type: ignore[attr-defined]
        m.format,  # type: ignore[attr-defined]
        m.data.dtype,  # type: ignore[attr-defined]
        m.data.tobytes(),  # type: ignore[attr-defined]
    )


def _message(rng: random.Random) -> object:
    t = ros2_typestore().types
    return t[TYPE](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](
                sec=rng.randint(-(2**31), 2**31 - 1), nanosec=rng.randint(0, 2**32 - 1)
            ),
            frame_id="".join(rng.choice("cam_é/0") for _ in range(rng.randint(0, 9))),
        ),
        format=rng.choice(["jpeg", "png", "", "bgr8; jpeg compressed bgr8", "rgb8; p"]),
        data=np.frombuffer(rng.randbytes(rng.randint(0, 40)), dtype=np.uint8),
    )


def test_decodes_what_rosbags_decodes_in_both_byte_orders() -> None:
    store, rng = ros2_typestore(), random.Random(0)
    for _ in range(400):
        msg = _message(rng)
        for little in (True, False):
            data = bytes(store.serialize_cdr(msg, TYPE, little_endian=little))
            ours = cdr_image.decode(data)
            assert _view(ours) == _view(store.deserialize_cdr(data, TYPE))
            assert not ours.data.flags.writeable  # a view of the payload, as rosbags gives


def test_damaged_bytes_fail_where_rosbags_fails_and_decode_alike_where_it_does_not() -> None:
    store, rng = ros2_typestore(), random.Random(1)
    verdicts = {"both read": 0, "both refused": 0}
    for _ in range(1500):
        data = bytearray(store.serialize_cdr(_message(rng), TYPE, little_endian=rng.random() < 0.8))
        cut = rng.randrange(len(data))
        match rng.randrange(4):
            case 0:
                del data[cut:]
            case 1:
                data[cut] = rng.getrandbits(8)
            case 2:
                data += bytes(rng.randint(1, 8))
            case _:
                data.insert(cut, rng.getrandbits(8))
        try:
            theirs: object = _view(store.deserialize_cdr(bytes(data), TYPE))
        except Exception:
            theirs = None
        try:
            ours: object = _view(cdr_image.decode(bytes(data)))
        except Exception:
            ours = None
        assert ours == theirs, bytes(data)
        verdicts["both refused" if ours is None else "both read"] += 1
    assert min(verdicts.values()) > 100  # both kinds of case were met


def test_only_the_upstream_schema_is_taken() -> None:
    generated = ros2_typestore().generate_msgdef(TYPE, ros_version=2)[0]
    assert cdr_image.is_standard(TYPE, generated.encode())
    assert cdr_image.is_standard(TYPE, UPSTREAM.encode())
    assert cdr_image.is_standard("sensor_msgs/CompressedImage", UPSTREAM.encode())
    short = UPSTREAM.replace("std_msgs/Header header", "Header header")
    assert cdr_image.is_standard(TYPE, short.encode())
    others = {
        "another type": ("sensor_msgs/msg/Image", UPSTREAM),
        "an extra field": (TYPE, UPSTREAM.replace("uint8[] data", "uint8[] data\nuint32 seq")),
        "a default value": (TYPE, UPSTREAM.replace("string format ", "string format 'jpeg' ")),
        "a constant": (TYPE, UPSTREAM.replace("uint8[] data", "uint8[] data\nint8 JPEG=1")),
        "a fixed-size array": (TYPE, UPSTREAM.replace("uint8[] data", "uint8[16] data")),
        "a ROS 1 header": (TYPE, UPSTREAM.replace("builtin_interfaces/Time stamp", "uint32 seq\nbuiltin_interfaces/Time stamp")),
        "no Time section": (TYPE, UPSTREAM.split(SEP + "MSG: builtin_interfaces/Time")[0]),
        "no sections": (TYPE, UPSTREAM.split(SEP)[0]),
        "a section without MSG:": (TYPE, UPSTREAM.replace("MSG: std_msgs/Header", "std_msgs/Header")),
    }  # fmt: skip
    for what, (name, text) in others.items():
        assert not cdr_image.is_standard(name, text.encode()), what
    assert not cdr_image.is_standard(TYPE, b"\xff\xfe not utf-8")


def _mcap_with_schema(path: Path, schema: str, frames: int = 3) -> Path:
    store = ros2_typestore()
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="ros2", library="logscan-tests")
        sid = w.register_schema(TYPE, "ros2msg", schema.encode())
        cid = w.register_channel(CAM, "cdr", sid)
        rng = random.Random(2)
        for i, t in enumerate(times_at(5, frames / 5)):
            data = bytes(store.serialize_cdr(_message(rng), TYPE))
            w.add_message(cid, t, data, t, sequence=i)
        w.finish()
    return path


def test_the_mcap_reader_takes_it_for_the_upstream_schema_alone(tmp_path: Path) -> None:
    plain = write_mcap_cdr(tmp_path / "plain.mcap", times_at(5, 1))
    upstream = _mcap_with_schema(tmp_path / "upstream.mcap", UPSTREAM)
    commented_field = UPSTREAM.replace("uint8[] data", "uint8[] data\n# uint32 not_a_field")
    odd = _mcap_with_schema(
        tmp_path / "odd.mcap", UPSTREAM.replace("uint8[] data", "uint8[] data\nstring note")
    )
    for path, ours in ((plain, True), (upstream, True), (odd, False)):
        with open_log(path) as log:
            raw = next(m for _, m in log.fetch(CAM, [0]))
            if ours:
                assert isinstance(log.decode(raw), cdr_image.CompressedImage), path.name
            else:  # rosbags' decoder; the payload has no `note` string, so it fails
                with pytest.raises(DecodeError, match=r"odd\.mcap"):
                    log.decode(raw)
    assert cdr_image.is_standard(TYPE, commented_field.encode())
