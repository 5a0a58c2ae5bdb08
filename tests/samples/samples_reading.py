"""Read sample logs with the format libraries directly (rosbags, mcap), independent of logscan.logs."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from rosbags.highlevel import AnyReader

from logscan.logs.typestore import ros1_typestore, ros2_typestore

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def is_foxglove(path: Path) -> bool:
    if path.suffix != ".mcap":
        return False
    with path.open("rb") as fh:
        return make_reader(fh).get_header().profile != "ros2"


def topics(path: Path) -> dict[str, tuple[str, int]]:
    """Topic -> (message type, count)."""
    if is_foxglove(path):
        with path.open("rb") as fh:
            summary = make_reader(fh).get_summary()
            assert summary is not None and summary.statistics is not None
            counts = summary.statistics.channel_message_counts
            return {
                ch.topic: (summary.schemas[ch.schema_id].name, counts[cid])
                for cid, ch in summary.channels.items()
            }
    store = ros1_typestore() if path.suffix == ".bag" else ros2_typestore()
    with AnyReader([path], default_typestore=store) as reader:
        return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}


def messages(path: Path, topic: str) -> Iterator[tuple[int, Any]]:
    """(log time, decoded message) of one topic; JSON channels come back as dicts."""
    if is_foxglove(path):
        with path.open("rb") as fh:
            reader = make_reader(fh, decoder_factories=[ProtobufDecoderFactory()])
            summary = reader.get_summary()
            assert summary is not None
            encodings = {c.message_encoding for c in summary.channels.values() if c.topic == topic}
            if encodings == {"json"}:
                for _schema, _channel, msg in reader.iter_messages(topics=[topic]):
                    yield msg.log_time, json.loads(msg.data)
            else:
                for _schema, _channel, msg, decoded in reader.iter_decoded_messages(topics=[topic]):
                    yield msg.log_time, decoded
        return
    store = ros1_typestore() if path.suffix == ".bag" else ros2_typestore()
    with AnyReader([path], default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, t, raw in reader.messages(connections=conns):
            yield t, reader.deserialize(raw, conn.msgtype)


def json_topic(path: Path, topic: str) -> list[tuple[int, Any]]:
    """A JSON topic (std_msgs/String, or a JSON channel) as (log time, document)."""
    out = []
    for t, m in messages(path, topic):
        out.append((t, m if isinstance(m, dict) else json.loads(m.data)))
    return out


def perception(path: Path, noisy: bool = False) -> list[tuple[int, list[dict[str, Any]]]]:
    """Perception as (camera stamp, objects) whatever the topic type.

    Each object has its ``phrase`` (vision_msgs logs carry the open-vocabulary query
    phrase as ``class_id``) and ``track`` (``Detection2D.id`` / JSON ``track_id``).
    Unstamped (``lagged``) JSON perception is tied to its frame by order: the
    samples publish one result per frame, sequentially.
    """
    tops = topics(path)
    prefix = "/perception/noisy/" if noisy else "/perception/"
    if prefix + "detections" in tops:
        out = []
        for _t, m in messages(path, prefix + "detections"):
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            objs = []
            for d in m.detections:
                cx, cy = d.bbox.center.position.x, d.bbox.center.position.y
                sx, sy = d.bbox.size_x, d.bbox.size_y
                objs.append(
                    {
                        "phrase": d.results[0].hypothesis.class_id,
                        "track": d.id,
                        "box": [cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2],
                        "score": d.results[0].hypothesis.score,
                    }
                )
            out.append((stamp, objs))
        return out
    docs = json_topic(path, prefix + "objects")
    for _t, doc in docs:
        for o in doc["objects"]:
            o["phrase"] = f"{o['label']} {o['predicate']}".strip()
            o["track"] = o.get("track_id", "")
    if docs and "stamp_ns" not in docs[0][1]:
        stamps = [doc["stamp_ns"] for _t, doc in json_topic(path, "/groundtruth/anomaly")]
        assert len(stamps) == len(docs)
        return [(s, doc["objects"]) for s, (_t, doc) in zip(stamps, docs, strict=True)]
    return [(doc["stamp_ns"], doc["objects"]) for _t, doc in docs]


def groundtruth() -> dict[str, Any]:
    data: dict[str, Any] = json.loads((SAMPLES / "groundtruth.json").read_text())
    return data


__all__ = [
    "SAMPLES",
    "groundtruth",
    "is_foxglove",
    "json_topic",
    "messages",
    "perception",
    "topics",
]
