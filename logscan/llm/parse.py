"""Reading the monitor's answers: JSON verdicts, the paper's free-text format, label logprobs.

``parse_answer`` returns ``None`` for an answer it cannot read; the monitor
turns that into an ``undetermined`` verdict (kept raw, never cached).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from logscan.records import ObjectVerdict

_ANOMALY_WORDS = {"anomaly", "anomalous", "abnormal", "yes", "true"}
_NORMAL_WORDS = {"normal", "no", "false"}

_OVERALL_DRIVING = re.compile(
    r"overall[^\n:]{0,40}?classification\s*[:\-]\s*[\*\"']*\s*(normal|anomaly|anomalous|abnormal)",
    re.IGNORECASE,
)
_OVERALL_MANIP = re.compile(
    r"misidentifiable\s+objects?\s+present[^\n:]{0,20}:\s*[\*\"']*\s*(yes|no)\b", re.IGNORECASE
)
_CLASS_LINE = re.compile(
    r"^\W*classification\s*[:\-]\s*[\*\"']*\s*(normal|anomaly|anomalous|abnormal)", re.IGNORECASE
)
_MISID_LINE = re.compile(
    r"^\W*misidentifiable\s+as\s+(block|bowl)[^:]*:\s*[\*\"']*\s*(yes|no)\b", re.I
)
_QUESTION = re.compile(r"^\s*(\d+[.)]|object\s|misidentifiable|overall)", re.IGNORECASE)


@dataclass(frozen=True, slots=True)
class ParsedAnswer:
    """What could be read from one answer."""

    label: Literal["normal", "anomaly"]
    objects: tuple[ObjectVerdict, ...]


def _word_label(value: Any) -> bool | None:
    if isinstance(value, bool):
        return value
    word = str(value).strip().strip(".*\"'").lower()
    if word in _ANOMALY_WORDS:
        return True
    if word in _NORMAL_WORDS:
        return False
    return None


def parse_json_answer(text: str) -> ParsedAnswer | None:
    """``{"objects": [{"object", "reasoning", "anomaly"}], "overall"}``, fenced or bare."""
    start, end = text.find("{"), text.rfind("}")
    if start < 0 or end <= start:
        return None
    try:
        data = json.loads(text[start : end + 1])
    except json.JSONDecodeError:
        return None
    if not isinstance(data, dict):
        return None
    overall = _word_label(data.get("overall", ""))
    if overall is None:
        return None
    objects = []
    for o in data.get("objects") or []:
        if not isinstance(o, dict):
            continue
        flag = _word_label(o.get("anomaly", False))
        objects.append(
            ObjectVerdict(str(o.get("object", "")), str(o.get("reasoning", "")), bool(flag))
        )
    return ParsedAnswer("anomaly" if overall else "normal", tuple(objects))


def _header(line: str) -> str | None:
    s = line.strip().strip("*#").strip()
    if s.endswith(":") and len(s) > 1 and not _QUESTION.match(s) and not _CLASS_LINE.match(s):
        return s[:-1].strip().strip("*\"'-").strip()
    return None


def parse_text_answer(text: str, profile: str = "driving") -> ParsedAnswer | None:
    """The paper's free-text format: per-object blocks, then the overall line (required)."""
    pattern = _OVERALL_MANIP if profile == "manipulation" else _OVERALL_DRIVING
    overall = pattern.findall(text)
    if not overall:
        return None
    label_word = overall[-1].lower()
    is_anomaly = label_word in _ANOMALY_WORDS
    objects: list[ObjectVerdict] = []
    name: str | None = None
    notes: list[str] = []
    flags: list[bool] = []

    def close() -> None:
        if name is not None and (flags or (profile == "driving" and notes)):
            objects.append(ObjectVerdict(name, " ".join(notes).strip(), any(flags)))

    for line in text.splitlines():
        head = _header(line)
        if head is not None:
            close()
            name, notes, flags = head, [], []
            continue
        if name is None:
            continue
        m_cls = _CLASS_LINE.match(line)
        m_mis = _MISID_LINE.match(line)
        if profile != "manipulation" and m_cls:
            flags.append(m_cls.group(1).lower() != "normal")
            close()
            name, notes, flags = None, [], []
        elif m_mis:
            flags.append(m_mis.group(2).lower() == "yes")
            notes.append(line.strip())
        elif line.strip() and not _OVERALL_DRIVING.search(line) and not _OVERALL_MANIP.search(line):
            notes.append(line.strip())
    close()
    return ParsedAnswer("anomaly" if is_anomaly else "normal", tuple(objects))


def parse_answer(text: str, profile: str = "driving") -> ParsedAnswer | None:
    """JSON first, then the free-text format; ``None`` when neither can be read."""
    return parse_json_answer(text) or parse_text_answer(text, profile)


def _norm(token: str) -> str:
    return token.strip().strip("\"'*.:").lower()


def _side(token: str, anomaly: str, normal: str) -> int:
    """+1 for a (prefix of the) anomaly word, -1 for the normal word, 0 otherwise."""
    t = _norm(token)
    if not t:
        return 0
    a, n = anomaly.lower(), normal.lower()
    hit_a = a.startswith(t) or t.startswith(a)
    hit_n = n.startswith(t) or t.startswith(n)
    if hit_a and not hit_n:
        return 1
    if hit_n and not hit_a:
        return -1
    return 0


#: (marker before the label, anomaly word, normal word) tried on token streams.
LABEL_MARKERS: tuple[tuple[str, str, str], ...] = (
    (r"\"overall\"\s*:\s*\"?\s*$", "anomaly", "normal"),
    (r"overall[^\n:]{0,40}?classification\s*[:\-]\s*[\*\"']*\s*$", "anomaly", "normal"),
    (r"misidentifiable\s+objects?\s+present[^\n:]{0,20}:\s*[\*\"']*\s*$", "yes", "no"),
)


def label_probability(
    tokens: Sequence[tuple[str, float, Sequence[tuple[str, float]]]],
    markers: Sequence[tuple[str, str, str]] = LABEL_MARKERS,
) -> float | None:
    """P(anomaly) at the overall label token of a logprob stream, or ``None``.

    ``tokens`` is ``(token, logprob, top_logprobs)`` per generated token. At the
    first token after an overall-label marker, the anomaly and normal
    alternatives among the top logprobs are renormalised against each other.
    """
    compiled = [(re.compile(m, re.IGNORECASE), a, n) for m, a, n in markers]
    text = ""
    for token, logprob, top in tokens:
        for rx, a, n in compiled:
            if rx.search(text[-200:]) and _side(token, a, n) != 0:
                pa = sum(math.exp(lp) for t, lp in top if _side(t, a, n) > 0)
                pn = sum(math.exp(lp) for t, lp in top if _side(t, a, n) < 0)
                if pa + pn > 0:
                    return pa / (pa + pn)
                p = math.exp(logprob)
                return p if _side(token, a, n) > 0 else 1.0 - p
        text += token
    return None


def stream_probability(choice: Any) -> tuple[float | None, bool]:
    """P(anomaly) at the overall label of a chat answer's token logprobs, and whether it had any."""
    lp = choice.get("logprobs") if isinstance(choice, dict) else None
    content = lp.get("content") if isinstance(lp, dict) else None
    if not content:
        return None, False
    tokens = [
        (
            str(t.get("token", "")),
            float(t.get("logprob", 0.0)),
            [
                (str(a.get("token", "")), float(a.get("logprob", -99)))
                for a in t.get("top_logprobs") or []
            ],
        )
        for t in content
        if isinstance(t, dict)
    ]
    return label_probability(tokens), True


__all__ = [
    "LABEL_MARKERS",
    "ParsedAnswer",
    "label_probability",
    "parse_answer",
    "parse_json_answer",
    "parse_text_answer",
    "stream_probability",
]
