"""ROS 2 bag folders with MCAP storage, written the way rosbag2 writes them.

rosbag2's MCAP storage plugin writes ``<bag>/<bag>_<k>.mcap`` (profile ``ros2``,
one schema per type with encoding ``ros2msg`` and the full definition, or no
definition when the type's package was not installed at record time) plus a
``metadata.yaml`` (version 9) listing the files and per-topic message counts.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from logfiles import _ros2_msgs
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from logscan.logs.typestore import ros2_typestore

#: A service-event definition as rosbag2 (Jazzy) stores it; rosbags cannot parse it.
SERVICE_EVENT_TYPE = "example_interfaces/srv/AddTwoInts_Event"
SERVICE_EVENT_DEF = """service_msgs/ServiceEventInfo info
AddTwoInts_Request[<=1] request
AddTwoInts_Response[<=1] response
================================================================================
MSG: service_msgs/ServiceEventInfo
uint8 REQUEST_SENT = 0
uint8 REQUEST_RECEIVED = 1
uint8 RESPONSE_SENT = 2
uint8 RESPONSE_RECEIVED = 3
uint8 event_type
builtin_interfaces/Time stamp
char[16] client_gid
int64 sequence_number
================================================================================
SRV: example_interfaces/srv/AddTwoInts
int64 a
int64 b
---
int64 sum
"""
SERVICE_TOPIC = "/add_two_ints/_service_event"


def _meta(
    name: str,
    files: list[tuple[str, int, int, int]],
    topics: dict[str, tuple[str, int]],
) -> dict[str, Any]:
    start = min(f[1] for f in files)
    end = max(f[2] for f in files)
    return {
        "rosbag2_bagfile_information": {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": end - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f[3] for f in files),
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": topic,
                        "type": typ,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": [],
                        "type_description_hash": "",
                    },
                    "message_count": n,
                }
                for topic, (typ, n) in sorted(topics.items())
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f[0] for f in files],
            "files": [
                {
                    "path": f[0],
                    "starting_time": {"nanoseconds_since_epoch": f[1]},
                    "duration": {"nanoseconds": f[2] - f[1]},
                    "message_count": f[3],
                }
                for f in files
            ],
            "custom_data": None,
            "ros_distro": "jazzy",
        }
    }


def write_rosbag2_mcap(
    folder: Path,
    times: Sequence[int],
    *,
    splits: int = 1,
    definitions: bool = True,
    service_events: int = 0,
    metadata: bool = True,
    compression: CompressionType = CompressionType.ZSTD,
) -> Path:
    """A rosbag2-style MCAP bag folder; messages are split evenly over ``splits`` files."""
    ts = ros2_typestore()
    folder.mkdir(parents=True)
    msgs = [
        (topic, typ, t, bytes(ts.serialize_cdr(m, typ)))
        for topic, typ, t, m in _ros2_msgs(times, False)
    ]
    for k in range(service_events):
        t = times[0] + k * 1000
        # ServiceEventInfo (event_type, stamp, gid, seq) + empty request/response sequences
        body = b"\x00\x01\x00\x00" + bytes(3) + b"\x00" + bytes(8) + bytes(16) + bytes(8) + bytes(8)
        msgs.append((SERVICE_TOPIC, SERVICE_EVENT_TYPE, t, body))
    msgs.sort(key=lambda m: m[2])
    per = -(-len(msgs) // splits)
    files: list[tuple[str, int, int, int]] = []
    counts: dict[str, tuple[str, int]] = {}
    for k in range(splits):
        part = msgs[k * per : (k + 1) * per]
        name = f"{folder.name}_{k}.mcap"
        with open(folder / name, "wb") as fh:
            w = McapWriter(fh, chunk_size=4096, compression=compression)
            w.start(profile="ros2", library="rosbag2")
            schemas: dict[str, int] = {}
            chans: dict[str, int] = {}
            for topic, typ, t, data in part:
                if typ not in schemas:
                    if typ == SERVICE_EVENT_TYPE:
                        text = SERVICE_EVENT_DEF
                    else:
                        text = ts.generate_msgdef(typ, ros_version=2)[0] if definitions else ""
                    schemas[typ] = w.register_schema(typ, "ros2msg" if text else "", text.encode())
                if topic not in chans:
                    chans[topic] = w.register_channel(topic, "cdr", schemas[typ])
                w.add_message(chans[topic], t, data, t)
            w.finish()
        files.append((name, part[0][2], part[-1][2], len(part)))
        for topic, typ, _, _ in part:
            counts[topic] = (typ, counts.get(topic, (typ, 0))[1] + 1)
    if metadata:
        (folder / "metadata.yaml").write_text(yaml.safe_dump(_meta(folder.name, files, counts)))
    return folder
