"""One log's rows of the frame index, from what the scan concluded about its frames.

The description embedding is MiniLM's vector of the frame's scene text
(:func:`~logscan.detectors.text.scene_text`: its objects' phrases and logged
descriptions), from the same per-process encoder the embedding detector uses, so a text
the detector embedded is not embedded again; an unobserved frame has no description and a
zero text vector (``observed`` false). The image vector is the backbone's pooled
features of the frame, as the scan handed them over
(:class:`~logscan.search.sink.IndexSink`); both are scaled to unit length and stored as
float32 (docs/search.md says why not float16).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from logscan.records import FrameResult, Interval, interval_key
from logscan.search.schema import COLUMNS, IMAGE_DIM, TEXT_DIM, schema


def unit_rows(x: np.ndarray) -> np.ndarray:
    """Each row of ``x`` scaled to unit length (zero rows stay zero), as float32."""
    x = np.asarray(x, dtype=np.float32)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return np.divide(x, n, out=np.zeros_like(x), where=n > 0)


def vector_array(x: np.ndarray, dim: int) -> Any:
    """``(N, dim)`` floats as a pyarrow fixed-size list column of float32."""
    import pyarrow as pa

    flat = np.ascontiguousarray(x, dtype=np.float32).reshape(-1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat, type=pa.float32()), dim)


def text_vectors(results: Sequence[FrameResult], encode: Any) -> tuple[np.ndarray, list[bool]]:
    """The unit MiniLM vectors of the frames' scene texts (zero where unobserved)."""
    from logscan.detectors.text import scene_text

    observed = [r.description is not None and r.description.observed for r in results]
    texts = [
        scene_text(r.description)
        for r, o in zip(results, observed, strict=True)
        if o and r.description
    ]
    out = np.zeros((len(results), TEXT_DIM), dtype=np.float32)
    if texts:
        out[np.asarray(observed)] = unit_rows(encode(texts))
    return out, observed


def log_rows(
    log: str,
    profile: str,
    results: Sequence[FrameResult],
    intervals: Sequence[Interval],
    features: Mapping[tuple[str, int], np.ndarray],
    thumbs: Mapping[tuple[str, int], str],
    encode: Any,
) -> Any:
    """The index rows of ``log`` (a pyarrow table); ``features`` and ``thumbs`` by (topic, t_ns)."""
    import pyarrow as pa

    text, observed = text_vectors(results, encode)
    image = np.zeros((len(results), IMAGE_DIM), dtype=np.float32)
    has_image = []
    for i, r in enumerate(results):
        f = features.get((r.topic, r.t_ns))
        has_image.append(f is not None)
        if f is not None:
            image[i] = f
    image = unit_rows(image)
    start = min((r.t_ns for r in results), default=0)
    by_id = {iv.id: iv for iv in intervals}
    keys = {i: interval_key(iv.log, iv.topic, iv.start_ns, iv.end_ns) for i, iv in by_id.items()}
    cols: dict[str, list[Any]] = {name: [] for name, _ in COLUMNS}
    for r, obs, img in zip(results, observed, has_image, strict=True):
        iid = r.interval_id if r.interval_id is not None and r.interval_id in by_id else -1
        cols["log"].append(log)
        cols["topic"].append(r.topic)
        cols["t_ns"].append(int(r.t_ns))
        cols["t_s"].append((int(r.t_ns) - start) / 1e9)
        cols["digest"].append(r.digest)
        cols["profile"].append(profile)
        cols["description"].append(r.description.text if obs and r.description else "")
        cols["observed"].append(bool(obs))
        cols["flagged"].append(r.fused_flag is True)
        cols["judged"].append(r.fused_flag is not None)
        cols["detectors"].append(",".join(r.flagged_by))
        cols["interval"].append(int(iid))
        cols["interval_key"].append(keys.get(iid, ""))
        cols["thumb"].append(thumbs.get((r.topic, r.t_ns), ""))
        cols["has_image"].append(img)
    sch = schema()
    arrays = [pa.array(cols[name], type=sch.field(name).type) for name, _ in COLUMNS]
    arrays += [vector_array(text, TEXT_DIM), vector_array(image, IMAGE_DIM)]
    return pa.Table.from_arrays(arrays, schema=sch)


__all__ = ["log_rows", "text_vectors", "unit_rows", "vector_array"]
