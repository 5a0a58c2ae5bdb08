"""Label scoring over HTTP: P(anomaly) from the next-token logprobs where the label is written.

A small model's free-text answer often cannot be parsed (SmolLM2-135M on
llama.cpp's server writes anything but the paper's format). The embedded
backends never parse: they end the prompt at the overall-label line and compare
the two label words' log-probabilities. This module does the same against an
OpenAI-compatible server that returns logprobs: the model's own answer (its
reasoning) is prefilled up to where the overall label is written, the server
generates one token with its ``top_logprobs``, and the anomaly and normal
alternatives among them (any case, with or without a leading space, a label's
first token or the whole word) are renormalised against each other.

Servers differ in how an answer can be prefilled, so the method is probed once
per endpoint and model (and remembered with the other capabilities):

* ``chat_continue``: ``/chat/completions`` with the prefill as a final assistant
  message and ``continue_final_message`` / ``add_generation_prompt: false`` (vLLM);
* ``chat``: the same without those keys (servers that continue a trailing
  assistant message by themselves, like llama.cpp's C++ server);
* ``completions``: ``/completions`` with the prompt rendered in ChatML, where the
  server's tokenizer has ``<|im_start|>`` as one token (llama-cpp-python,
  which starts a new assistant turn after a trailing assistant message);
* ``none``: nothing continues a prefill; answers are parsed only.

The probe prefills ``a b c ... j`` and asks for the next token: a method works
when the server's most likely next token is `` k``, with its leading space (any
model continues the alphabet; a server that starts a new turn does not, or
begins a message ``k l m``, without the space).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from logscan.llm.http_faults import Fatal, Refused, Retryable
from logscan.llm.local import chat_prompt
from logscan.llm.transport import HTTPTransport

#: Scoring methods, probed in this order.
METHODS = ("chat_continue", "chat", "completions")
#: How many alternatives the label token is read from (OpenAI's maximum).
TOP_K = 20
#: P(anomaly) at or above which a scored (unparsed) answer is labelled anomaly.
LABEL_THRESHOLD = 0.5
#: Most of an unparsed answer prefilled before the label line (characters).
MAX_PREFILL_CHARS = 6000

PROBE_MESSAGES = ({"role": "user", "content": "Continue the sequence of letters."},)
PROBE_PREFILL = "a b c d e f g h i j"
PROBE_NEXT = "k"

#: (marker after which an answer writes its overall label, is the JSON form)
_MARKERS = (
    (re.compile(r"\"overall\"\s*:\s*\"", re.I), True),
    (re.compile(r"overall[^\n:]{0,40}?classification\s*[:\-]", re.I), False),
    (re.compile(r"misidentifiable\s+objects?\s+present[^\n:]{0,20}:", re.I), False),
)
#: The JSON verdict's label words (VERDICT_SCHEMA's enum), whatever the template's are.
JSON_LABELS = ("anomaly", "normal")


@dataclass(frozen=True, slots=True)
class LabelScore:
    """One scoring request's outcome: ``p_anomaly`` or why there is none.

    ``outside_top_k``: the server answered, but neither label was among the
    top alternatives (counted by the monitor, never read as normal).
    """

    p_anomaly: float | None
    method: str
    attempts: int = 0
    retries: int = 0
    outside_top_k: bool = False
    error: str = ""
    top: tuple[tuple[str, float], ...] = ()


def prefill_for(
    answer: str, score_prefix: str, labels: tuple[str, str]
) -> tuple[str, tuple[str, str]]:
    """The assistant text to prefill and the (anomaly, normal) words expected next.

    An answer that reached its overall-label marker is cut right after it (the
    JSON form expects the schema's lowercase words); any other answer is kept,
    bounded, and the template's ``score_prefix`` line is appended.
    """
    best: tuple[int, bool] | None = None
    for rx, is_json in _MARKERS:
        for m in rx.finditer(answer):
            if best is None or m.end() > best[0]:
                best = (m.end(), is_json)
    if best is not None:
        end, is_json = best
        return answer[:end], (JSON_LABELS if is_json else labels)
    body = answer.strip()[-MAX_PREFILL_CHARS:]
    return (f"{body}\n{score_prefix}" if body else score_prefix), labels


def _norm(token: str) -> str:
    return token.strip().strip("\"'*_`").lower()


def label_side(token: str, anomaly: str, normal: str) -> int:
    """+1 when ``token`` starts the anomaly word, -1 the normal word, 0 neither (or both).

    Case and surrounding space are ignored; a token counts when it is the whole
    word (with trailing punctuation) or a prefix of at least two letters (the
    word's first sub-word token: SmolLM2 writes " Anomaly" as " An" + "omaly").
    """
    t = _norm(token).rstrip(".,:;!")
    if not t:
        return 0
    sides = []
    for side, word in ((1, anomaly.lower()), (-1, normal.lower())):
        if t == word or (len(t) >= 2 and word.startswith(t)):
            sides.append(side)
    return sides[0] if len(sides) == 1 else 0


def read_label(top: Sequence[tuple[str, float]], labels: tuple[str, str]) -> float | None:
    """P(anomaly) among the label alternatives of one token's top logprobs; ``None`` if absent."""
    anomaly, normal = labels
    seen: dict[str, float] = {}
    for token, logprob in top:
        seen.setdefault(token, logprob)
    pa = pn = 0.0
    for token, logprob in seen.items():
        side = label_side(token, anomaly, normal)
        if side > 0:
            pa += math.exp(logprob)
        elif side < 0:
            pn += math.exp(logprob)
    if pa + pn <= 0.0:
        return None
    return pa / (pa + pn)


def first_token_top(data: Mapping[str, Any], method: str) -> list[tuple[str, float]]:
    """The first generated token and its alternatives, from a chat or completions body."""
    choice = (data.get("choices") or [{}])[0]
    lp = choice.get("logprobs") if isinstance(choice, dict) else None
    if not isinstance(lp, dict):
        return []
    out: list[tuple[str, float]] = []
    if method == "completions":
        tokens, lps = lp.get("tokens") or [], lp.get("token_logprobs") or []
        if tokens and lps and lps[0] is not None:
            out.append((str(tokens[0]), float(lps[0])))
        tops = lp.get("top_logprobs") or []
        if tops and isinstance(tops[0], dict):
            out += [(str(t), float(v)) for t, v in tops[0].items() if v is not None]
        return out
    content = lp.get("content") or []
    if content and isinstance(content[0], dict):
        first = content[0]
        out.append((str(first.get("token", "")), float(first.get("logprob", -99.0))))
        out += [
            (str(a.get("token", "")), float(a.get("logprob", -99.0)))
            for a in first.get("top_logprobs") or []
            if isinstance(a, dict)
        ]
    return out


def score_body(
    model: str,
    method: str,
    messages: Sequence[Mapping[str, str]],
    prefill: str,
    k: int = TOP_K,
) -> tuple[str, dict[str, Any]]:
    """``(path, body)`` of a one-token request that continues ``prefill``."""
    base: dict[str, Any] = {"model": model, "max_tokens": 1, "temperature": 0.0}
    if method == "completions":
        prompt = chat_prompt(messages, "<|im_start|>", prefill)
        return "completions", {**base, "prompt": prompt, "logprobs": k}
    body = {
        **base,
        "messages": [*map(dict, messages), {"role": "assistant", "content": prefill}],
        "logprobs": True,
        "top_logprobs": k,
    }
    if method == "chat_continue":
        body.update(continue_final_message=True, add_generation_prompt=False)
    return "chat/completions", body


async def score_label(
    transport: HTTPTransport,
    model: str,
    method: str,
    messages: Sequence[Mapping[str, str]],
    prefill: str,
    labels: tuple[str, str],
) -> LabelScore:
    """Ask for the token after ``prefill`` and read the label probability from it."""
    path, body = score_body(model, method, messages, prefill)
    try:
        data, attempts, retries = await transport.post_json(path, body)
    except (Refused, Fatal, Retryable) as err:
        return LabelScore(None, method, error=f"label scoring request failed: {err.cause}")
    top = first_token_top(data, method)
    if not top:
        return LabelScore(None, method, attempts, retries, error="no logprobs in the answer")
    p = read_label(top, labels)
    if p is None:
        shown = ", ".join(repr(t) for t, _ in top[:5])
        return LabelScore(
            None,
            method,
            attempts,
            retries,
            outside_top_k=True,
            error=f"neither {labels[0]!r} nor {labels[1]!r} among the top {len(top)} tokens ({shown}, ...)",
            top=tuple(top),
        )
    return LabelScore(p, method, attempts, retries, top=tuple(top))


def _continues(token: str) -> bool:
    """Whether ``token`` continues ``... i j`` (``" k"``): a new message would start ``"k"``.

    The leading space is the tell (raw byte-level and SentencePiece forms too): a
    server that starts a new turn may well have the model answer ``k l m ...``.
    """
    return (
        token[:1] in (" ", "\u2581", "\u0120") and _norm(token.lstrip("\u2581\u0120")) == PROBE_NEXT
    )


async def _uses_chatml(transport: HTTPTransport, model: str) -> bool:
    """Whether the server's tokenizer has ``<|im_start|>`` as one token (llama-cpp-python, llama.cpp)."""
    root = re.sub(r"/v\d+$", "", transport.base_url)
    for url, payload, key in (
        (f"{root}/extras/tokenize", {"input": "<|im_start|>", "model": model}, "tokens"),
        (f"{root}/tokenize", {"content": "<|im_start|>", "parse_special": True}, "tokens"),
    ):
        resp = await transport.post_quietly(url, payload)
        if resp is None:
            continue
        try:
            if resp.status_code == 200:
                tokens = resp.json().get(key)
                if isinstance(tokens, list):
                    return len(tokens) == 1
        except (ValueError, AttributeError):
            continue
    return False


async def probe_scoring(transport: HTTPTransport, model: str) -> tuple[str, list[str]]:
    """The first method whose prefill the server continues (``none`` if none does), and notes."""
    notes: list[str] = []
    labels = (PROBE_NEXT, "zz")
    skip_chat = False
    for method in METHODS:
        if method == "chat" and skip_chat:
            notes.append(
                "chat: skipped (the server ignored the continue keys and started a new turn)"
            )
            continue
        if method == "completions" and not await _uses_chatml(transport, model):
            notes.append("completions: the server's template is not known to be ChatML")
            continue
        s = await score_label(transport, model, method, PROBE_MESSAGES, PROBE_PREFILL, labels)
        top = max(s.top, key=lambda t: t[1])[0] if s.top else ""
        if _continues(top):
            return method, notes
        if s.error and not s.top:
            notes.append(f"{method}: {s.error}")
        else:
            notes.append(f"{method}: the prefill was not continued (next token {top!r})")
            skip_chat = skip_chat or method == "chat_continue"
    return "none", notes


__all__ = [
    "JSON_LABELS",
    "LABEL_THRESHOLD",
    "METHODS",
    "TOP_K",
    "LabelScore",
    "first_token_top",
    "label_side",
    "prefill_for",
    "probe_scoring",
    "read_label",
    "score_body",
    "score_label",
]
