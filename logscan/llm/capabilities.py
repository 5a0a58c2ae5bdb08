"""What an OpenAI-compatible server can do, learned per endpoint and model.

Servers differ in what they accept: vLLM and hosted APIs take ``response_format``
``json_schema``; llama.cpp's servers take ``json_object`` with a ``schema``, which
they compile into a grammar (llama-cpp-python refuses ``json_schema`` with a 500
whose body names the field); Ollama takes ``json_object``; some take neither. Some
return token ``logprobs``, some ignore the flag, some refuse it.
:class:`Capabilities` records the best structured-output mode that works
(``json_schema`` -> ``json_object_schema`` -> ``json_object`` with the schema in
the prompt -> the paper's free text), whether logprobs come back and whether
``n`` > 1 is honoured;
:func:`refused_field` reads a refusal, whatever its status code.
Capabilities are remembered in the cache under :data:`NS_CAPS`, keyed by
base URL and model, for a short TTL.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

#: Structured-output modes, best first.
Mode = Literal["json_schema", "json_object_schema", "json_object", "text"]
#: ``json_object_schema``: ``{"type": "json_object", "schema": ...}``, the form with which
#: llama.cpp's C++ server and llama-cpp-python constrain the answer to the schema by
#: grammar, so that even a small model's answer parses and writes its label.
MODES: tuple[Mode, ...] = ("json_schema", "json_object_schema", "json_object", "text")

#: How the overall label can be scored from logprobs (see logscan.llm.label_scoring).
SCORING_METHODS = ("chat_continue", "chat", "completions", "none")

#: Cache namespace of learned capabilities.
NS_CAPS = "llm_caps"

#: How long learned capabilities are trusted (seconds) unless configured otherwise.
DEFAULT_TTL_S = 900.0

#: Statuses with which servers refuse a request field (llama-cpp-python answers 500).
REFUSAL_STATUS = frozenset({400, 404, 415, 422, 500, 501})

_FORMAT_WORDS = re.compile(r"response_format|json_schema|json_object|structured output", re.I)
_LOGPROB_WORDS = re.compile(r"logprobs", re.I)
_STREAM_WORDS = re.compile(r"\bstream(_options)?\b", re.I)
_N_WORDS = re.compile(r"""["'`]n["'`]|\bn must\b|\bparameter n\b|\bn > ?1\b|\bn=\d""", re.I)


@dataclass(frozen=True, slots=True)
class Capabilities:
    """The request features one endpoint + model accepts.

    ``logprobs`` / ``n``: ``None`` while unknown. ``scoring``: how the overall
    label is scored from logprobs (:mod:`logscan.llm.label_scoring`:
    ``chat_continue``, ``chat``, ``completions``, ``none``), ``None`` until
    probed. ``source`` says how it was
    learned (``default``, ``config``, ``response``, ``refusal``, ``probe``,
    ``cache``); ``notes`` keep the refusals that taught it, for the report.
    ``ceiling``: the most requests at once, where the server cut an answer short
    with one more in flight (llama-cpp-python), so that a later scan does not try.
    """

    mode: Mode = "json_schema"
    logprobs: bool | None = None
    n: bool | None = None
    scoring: str | None = None
    ceiling: int | None = None
    source: str = "default"
    learned_at: float = 0.0
    notes: tuple[str, ...] = ()

    def downgraded(self, why: str) -> Capabilities | None:
        """The next mode down after ``mode`` was refused, ``None`` below free text.

        ``json_object_schema`` refused for anything but its ``schema`` key (the type, or
        ``response_format`` itself) goes straight to free text: plain ``json_object`` is
        the same request without that key, and would be refused alike.
        """
        i = MODES.index(self.mode)
        if i + 1 >= len(MODES):
            return None
        if self.mode == "json_object_schema" and "schema" not in why.lower():
            i = MODES.index("json_object")
        note = f"{self.mode} refused: {why}"
        return replace(
            self,
            mode=MODES[i + 1],
            source="refusal",
            learned_at=time.time(),
            notes=(*self.notes, note)[-6:],
        )

    def with_note(self, note: str, **changes: Any) -> Capabilities:
        return replace(self, notes=(*self.notes, note)[-6:], learned_at=time.time(), **changes)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["notes"] = list(self.notes)
        return d

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Capabilities | None:
        """Read a cached record back; ``None`` when it is not one."""
        mode = data.get("mode")
        if mode not in MODES:
            return None
        lp, n, sc = data.get("logprobs"), data.get("n"), data.get("scoring")
        cap = data.get("ceiling")
        return cls(
            mode=mode,
            logprobs=lp if isinstance(lp, bool) else None,
            n=n if isinstance(n, bool) else None,
            scoring=sc if sc in SCORING_METHODS else None,
            ceiling=cap
            if isinstance(cap, int) and not isinstance(cap, bool) and cap >= 1
            else None,
            source=str(data.get("source", "cache")),
            learned_at=float(data.get("learned_at") or 0.0),
            notes=tuple(str(x) for x in data.get("notes") or ()),
        )

    def fresh(self, ttl_s: float, now: float | None = None) -> bool:
        """Whether a record learned at ``learned_at`` is still within ``ttl_s``."""
        now = time.time() if now is None else now
        return 0.0 <= now - self.learned_at < ttl_s

    def summary(self) -> dict[str, Any]:
        """What the run's metadata and report show."""
        return {
            "response_format": self.mode,
            "logprobs": self.logprobs,
            "n": self.n,
            "label_scoring": self.scoring,
            "concurrency_ceiling": self.ceiling,
            "learned_from": self.source,
            "notes": list(self.notes),
        }


def refused_field(status: int, text: str, sent: Mapping[str, Any]) -> str | None:
    """The request field a refusal names: ``response_format``, ``logprobs``, ``n``, ``stream``
    or ``None``.

    Only fields that were ``sent`` count, and only when the body names them: a
    bare 500 is a server fault (retried), not a refusal.
    """
    if status not in REFUSAL_STATUS or not text:
        return None
    if "response_format" in sent and _FORMAT_WORDS.search(text):
        return "response_format"
    if ("logprobs" in sent or "top_logprobs" in sent) and _LOGPROB_WORDS.search(text):
        return "logprobs"
    if "n" in sent and _N_WORDS.search(text):
        return "n"
    if "stream" in sent and _STREAM_WORDS.search(text):
        return "stream"
    return None


def _key(backend: Any) -> str:
    from logscan.cache import make_key

    return make_key(NS_CAPS, backend.endpoint, backend.model)


def recall(cache: Any, backend: Any, ttl_s: float) -> Capabilities | None:
    """Install the capabilities remembered for ``backend``'s endpoint and model, if fresh.

    Returns what was installed (``None``: nothing, or the backend knew already).
    """
    if backend.capabilities_known:
        return None
    hit = cache.get_json(NS_CAPS, _key(backend))
    caps = Capabilities.from_json(hit) if isinstance(hit, dict) else None
    if caps is None or not caps.fresh(ttl_s):
        return None
    backend.adopt(replace(caps, source="cache"))
    installed: Capabilities = backend.capabilities
    return installed


def remember(cache: Any, backend: Any, recalled: Capabilities | None) -> None:
    """Store what ``backend`` learned (unless it is just what was ``recalled``)."""
    caps: Capabilities = backend.capabilities
    if backend.capabilities_known and caps != recalled:
        cache.put_json(NS_CAPS, _key(backend), caps.to_json())


__all__ = [
    "DEFAULT_TTL_S",
    "MODES",
    "NS_CAPS",
    "REFUSAL_STATUS",
    "SCORING_METHODS",
    "Capabilities",
    "Mode",
    "recall",
    "refused_field",
    "remember",
]
