"""How the monitor keeps the answers it could read: content-addressed in the run cache.

An answer's key (:func:`answer_key`) is everything that shapes it: the backend, its model
and fingerprint (never an API key: a backend's fingerprint leaves credentials out), the
prompt templates' digest, the rendered prompt, the sampling settings, the structured-output
mode (and, for a grammar, the bounded schema's digest), whether logprobs were asked for,
and the ensemble sample. The entry (:class:`StoredAnswer`) keeps the answer's text, its
P(anomaly), the model that wrote it and, where its label was scored rather than written,
how and which label. Unreadable answers and errors are never stored.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from logscan.cache import make_key
from logscan.llm.base import LLMBackend, LLMRequest

#: Cache namespace of LLM answers.
NS_LLM = "llm"


def answer_key(
    backend: LLMBackend, templates_digest: str, request: LLMRequest, sample: int, logprobs: bool
) -> str:
    """Content address of one answer: backend, model, templates, prompt, sampling, mode."""
    prompt = hashlib.sha256(json.dumps(list(map(dict, request.messages))).encode()).hexdigest()
    sampling: dict[str, Any] = {
        "temperature": request.temperature,
        "max_tokens": request.max_tokens,
        "seed": request.seed,
        "mode": request.mode or ("json_schema" if request.json_schema is not None else "text"),
        "logprobs": bool(logprobs),
        "sample": sample,
    }
    if request.mode == "json_object_schema":  # the grammar's bounds shape the answer too
        sampling["schema"] = hashlib.sha256(
            json.dumps(request.json_schema, sort_keys=True).encode()
        ).hexdigest()[:16]
    return make_key(
        NS_LLM,
        backend.name,
        backend.model,
        dict(backend.fingerprint),
        templates_digest,
        prompt,
        sampling,
    )


@dataclass(frozen=True)
class StoredAnswer:
    """One cached answer: ``scored`` (the label-scoring method) and ``label`` are set where
    the label was scored rather than written."""

    text: str
    p_anomaly: float | None
    model: str
    scored: str = ""
    label: str | None = None

    def entry(self) -> dict[str, Any]:
        out: dict[str, Any] = {"text": self.text, "p_anomaly": self.p_anomaly, "model": self.model}
        if self.scored:
            out.update(scored=self.scored, label=self.label)
        return out

    @classmethod
    def from_entry(cls, hit: Mapping[str, Any]) -> StoredAnswer:
        return cls(
            text=str(hit.get("text", "")),
            p_anomaly=hit.get("p_anomaly"),
            model=str(hit.get("model", "")),
            scored=str(hit.get("scored") or ""),
            label=hit.get("label"),
        )


__all__ = ["NS_LLM", "StoredAnswer", "answer_key"]
