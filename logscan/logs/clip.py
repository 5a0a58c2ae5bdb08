"""Cut a time window of any log into a standalone MCAP with every topic.

A video camera's part of the clip starts at the keyframe at or before the window's
start, so that the clip decodes on its own (its other topics start at the window).

Schemas and encodings are carried over from the source (ROS 1 bags as the
``ros1`` profile with ``ros1msg`` schemas from the bag's definitions, ROS 2
storages as ``cdr`` with ``ros2msg`` schemas from the type store), so Foxglove,
rerun and ``ros2 bag play`` open the clip as they would the source.
"""

from __future__ import annotations

from pathlib import Path

from mcap.writer import CompressionType, Writer

from logscan._io import atomic_path
from logscan.errors import LogReadError
from logscan.logs.base import LogReader
from logscan.logs.discover import open_log

#: MCAP profile of the clip by source format; protobuf and JSON have none.
_PROFILES = {
    "ros1-bag": "ros1",
    "mcap-ros1": "ros1",
    "ros2-bag": "ros2",
    "ros2-db3": "ros2",
    "mcap-ros2": "ros2",
}


def write_clip(src_path: Path | str, dst_path: Path | str, start_ns: int, end_ns: int) -> int:
    """Write the messages of ``src_path`` with log time in ``[start_ns, end_ns]``; return their count."""
    if end_ns < start_ns:
        raise LogReadError(
            f"{str(src_path)!r}: clip window ends ({end_ns}) before it starts ({start_ns})"
        )
    count = 0
    with open_log(src_path) as log, atomic_path(dst_path) as tmp, open(tmp, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.NONE)
        profile = _PROFILES.get(log.info.format, "")
        writer.start(profile=profile, library="logscan")
        schemas: dict[tuple[str, str, bytes], int] = {}
        channels: dict[tuple[str, str, int], int] = {}
        starts = _video_starts(log, start_ns, end_ns)
        first = min([start_ns, *starts.values()])
        for raw in log.raw_messages(None, first, end_ns):
            if raw.log_time_ns < starts.get(raw.topic, start_ns):
                continue
            skey = (raw.schema_name, raw.schema_encoding, raw.schema_data)
            sid = schemas.get(skey)
            if sid is None:
                sid = 0 if not raw.schema_name else writer.register_schema(*skey)
                schemas[skey] = sid
            ckey = (raw.topic, raw.message_encoding, sid)
            cid = channels.get(ckey)
            if cid is None:
                cid = channels[ckey] = writer.register_channel(raw.topic, raw.message_encoding, sid)
            writer.add_message(cid, raw.log_time_ns, raw.data, raw.publish_time_ns)
            count += 1
        writer.finish()
    return count


def _video_starts(log: LogReader, start_ns: int, end_ns: int) -> dict[str, int]:
    """Per video camera with a message in the window, the log time of the keyframe at or
    before the window's first message of that camera."""
    import numpy as np

    from logscan.logs.video import video_topic

    out: dict[str, int] = {}
    for cam in log.info.topics_with_role("camera"):
        video = video_topic(log, cam.name)
        if video is None:
            continue
        times = log.message_times(cam.name)
        j = int(np.searchsorted(times, max(start_ns, 0), side="left"))
        if j >= times.size or int(times[j]) > end_ns:
            continue
        k = video.keyframe_before(j)
        if k is not None:
            out[cam.name] = int(times[k])
    return out


__all__ = ["write_clip"]
