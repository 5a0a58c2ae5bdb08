"""The LLM monitor: scene descriptions -> verdicts, deduplicated, cached and concurrent.

For each description the monitor renders the profile's prompt (and, with an
ensemble of K, K-1 more with the objects shuffled: the paper saw answers flip
with description order), asks the backend, parses the answer and combines the
variants into one :class:`Verdict` with a score in [0, 1]. Identical prompts
(consecutive frames often describe the same scene) are asked once; answers are
stored content-addressed in the cache; errors and unreadable answers are never
stored, and end as ``undetermined`` verdicts rather than exceptions.

Against a server backend (:class:`~logscan.llm.base.NegotiatingBackend`) the
monitor renders each prompt for the structured-output mode the server accepts:
while that is unknown, the first request goes alone and teaches it (a refusal
moves to the next mode, and the prompt is rendered again); what was learned is
remembered in the cache for ``capabilities_ttl_s``. When the endpoint's circuit
breaker opens, the remaining descriptions are not asked and end
``undetermined`` with ``error="not asked: <endpoint>: <cause>"``.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import random
import threading
from collections.abc import Awaitable, Sequence
from dataclasses import dataclass, replace
from typing import Any, TypeVar

from logscan.cache import Cache, make_key
from logscan.errors import ConfigError, LLMError
from logscan.llm.base import (
    BreakerOpen,
    FormatRefused,
    LLMBackend,
    LLMRequest,
    LLMResponse,
    NegotiatingBackend,
    RequestFailed,
)
from logscan.llm.capabilities import DEFAULT_TTL_S, MODES, NS_CAPS, Capabilities
from logscan.llm.parse import ParsedAnswer, parse_answer
from logscan.llm.prompts import (
    PROFILES,
    VERDICT_SCHEMA,
    PromptTemplates,
    load_templates,
    render_messages,
)
from logscan.records import ObjectVerdict, SceneDescription, Verdict, VerdictLabel

#: Cache namespace of LLM answers.
NS_LLM = "llm"
T = TypeVar("T")


@dataclass
class MonitorStats:
    """What one monitor did.

    ``requests``: requests sent to the backend (retries and format fallbacks
    included); ``retried``: how many were retries; ``failed``: answers that
    failed for good (``errors`` is the same count, kept for old readers);
    ``skipped_by_breaker``: answers not asked because the breaker was open.
    """

    descriptions: int = 0
    requests: int = 0
    retried: int = 0
    failed: int = 0
    skipped_by_breaker: int = 0
    cache_hits: int = 0
    dedup_hits: int = 0
    empty: int = 0
    undetermined: int = 0
    errors: int = 0


@dataclass(frozen=True, slots=True)
class _Answer:
    parsed: ParsedAnswer | None
    raw: str
    p_anomaly: float | None
    cached: bool
    error: str | None = None
    model: str = ""


def _run_sync(coro: Awaitable[T]) -> T:
    """Run ``coro`` to completion from sync code, also when a loop already runs here."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return asyncio.run(coro)  # type: ignore[arg-type]
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = asyncio.run(coro)  # type: ignore[arg-type]
        except BaseException as err:  # pragma: no cover - re-raised below
            box["error"] = err

    t = threading.Thread(target=target)
    t.start()
    t.join()
    if "error" in box:
        raise box["error"]
    value: T = box["value"]
    return value


_RERENDER = object()  # the mode changed under a request: render it again


class Monitor:
    """Judge scene descriptions with an LLM backend (see the module docstring)."""

    def __init__(
        self,
        backend: LLMBackend,
        *,
        profile: str = "driving",
        cache: Cache | None = None,
        ensemble: int = 0,
        temperature: float = 0.0,
        templates: PromptTemplates | None = None,
        concurrency: int = 8,
        structured: bool | None = None,
        max_tokens: int = 1024,
        seed: int = 0,
        capabilities_ttl_s: float = DEFAULT_TTL_S,
    ) -> None:
        if profile not in PROFILES:
            raise ConfigError(
                f"unknown monitor profile {profile!r}; choose one of {list(PROFILES)}"
            )
        if ensemble < 0:
            raise ConfigError(f"monitor: ensemble must be >= 0, got {ensemble!r}")
        if temperature < 0:
            raise ConfigError(f"monitor: temperature must be >= 0, got {temperature!r}")
        self.backend = backend
        self.profile = profile
        self.cache = cache
        self.ensemble = int(ensemble)
        self.temperature = float(temperature)
        self.templates = templates or load_templates(profile)
        if self.templates.profile != profile:
            raise ConfigError(
                f"monitor: templates are for profile {self.templates.profile!r}, not {profile!r}"
            )
        self.concurrency = max(1, int(concurrency))
        self.negotiating = isinstance(backend, NegotiatingBackend)
        if structured is None and self.negotiating:
            structured = backend.structured != "text"  # type: ignore[attr-defined]
        elif structured is None:
            structured = bool(getattr(backend, "structured", False))
        self.structured = structured
        self.max_tokens = int(max_tokens)
        self.seed = int(seed)
        self.capabilities_ttl_s = float(capabilities_ttl_s)
        self.stats = MonitorStats()
        self._gate: asyncio.Lock | None = None
        self._caps_loaded = False

    # -- public -------------------------------------------------------------
    def judge(self, descriptions: Sequence[SceneDescription]) -> list[Verdict]:
        """One verdict per description, in order (synchronous wrapper of :meth:`judge_many`)."""

        async def run() -> list[Verdict]:
            try:
                return await self.judge_many(descriptions)
            finally:
                await self.backend.aclose()

        return _run_sync(run())

    async def judge_many(self, descriptions: Sequence[SceneDescription]) -> list[Verdict]:
        """Judge all descriptions concurrently (at most ``concurrency`` backend calls at once)."""
        sem = asyncio.Semaphore(self.concurrency)
        self._gate = asyncio.Lock()
        self._load_capabilities()
        inflight: dict[str, asyncio.Task[_Answer]] = {}
        self.stats.descriptions += len(descriptions)
        try:
            return list(
                await asyncio.gather(*(self._judge_one(d, sem, inflight) for d in descriptions))
            )
        finally:
            self._store_capabilities()

    @property
    def tripped(self) -> str | None:
        """``"<endpoint>: <cause>"`` once the backend's circuit breaker has opened, else ``None``."""
        if self.negotiating and self.backend.breaker.is_open:  # type: ignore[attr-defined]
            line: str = self.backend.breaker.line()  # type: ignore[attr-defined]
            return line
        return None

    @property
    def warnings(self) -> list[str]:
        """Warnings of the backend (e.g. no API key for a public endpoint)."""
        return list(self.backend.warnings) if self.negotiating else []  # type: ignore[attr-defined]

    def capabilities(self) -> dict[str, Any]:
        """What the run's metadata says about the mode used (structured output, logprobs)."""
        if not self.negotiating:
            return {"response_format": self.mode(), "logprobs": None, "learned_from": "backend"}
        caps: Capabilities = self.backend.capabilities  # type: ignore[attr-defined]
        out = caps.summary()
        if not self.backend.capabilities_known:  # type: ignore[attr-defined]
            out["learned_from"] = "not learned (no request answered)"
        return out

    def mode(self) -> str:
        """The structured-output mode prompts are rendered for now."""
        if not self.structured:
            return "text"
        if self.negotiating:
            mode: str = self.backend.capabilities.mode  # type: ignore[attr-defined]
            return mode
        return "json_schema"

    # -- capabilities, remembered per endpoint and model --------------------
    def _caps_key(self) -> str:
        b = self.backend
        return make_key(NS_CAPS, b.endpoint, b.model)  # type: ignore[attr-defined]

    def _load_capabilities(self) -> None:
        if not self.negotiating or self.cache is None or self._caps_loaded:
            return
        self._caps_loaded = True
        if self.backend.capabilities_known:  # type: ignore[attr-defined]
            return
        hit = self.cache.get_json(NS_CAPS, self._caps_key())
        caps = Capabilities.from_json(hit) if isinstance(hit, dict) else None
        if caps is not None and caps.fresh(self.capabilities_ttl_s):
            self.backend.adopt(replace(caps, source="cache"))  # type: ignore[attr-defined]

    def _store_capabilities(self) -> None:
        if not self.negotiating or self.cache is None:
            return
        caps: Capabilities = self.backend.capabilities  # type: ignore[attr-defined]
        if self.backend.capabilities_known and caps.source != "cache":  # type: ignore[attr-defined]
            self.cache.put_json(NS_CAPS, self._caps_key(), caps.to_json())

    def _candidates(self) -> list[tuple[str, bool]]:
        """(mode, logprobs) combinations a cached answer may have been stored under."""
        if not self.negotiating:
            return [(self.mode(), False)]
        b: Any = self.backend
        if b.capabilities_known:
            return [(self.mode(), b.asks_logprobs())]
        modes = [self.mode()] if not self.structured or b.structured != "auto" else list(MODES)
        lps = [b.logprobs_setting] if b.logprobs_setting is not None else [True, False]
        return [(m, lp) for m in modes for lp in lps]

    # -- one description ----------------------------------------------------
    def variants(self, description: SceneDescription) -> list[tuple[list[int], int]]:
        """``(object order, sample index)`` per ensemble member; member 0 keeps the logged order."""
        n = len(description.objects)
        k = max(1, self.ensemble)
        rng = random.Random(int(description.digest()[:16], 16) ^ self.seed)
        out = []
        for i in range(k):
            order = list(range(n))
            if i > 0:
                rng.shuffle(order)
            out.append((order, i if self.temperature > 0 else 0))
        return out

    def request_for(
        self, description: SceneDescription, order: Sequence[int], mode: str | None = None
    ) -> LLMRequest:
        """The backend request of one description in one object order, rendered for ``mode``."""
        mode = mode or self.mode()
        structured = mode != "text"
        return LLMRequest(
            messages=render_messages(
                self.templates,
                description,
                order=order,
                structured=structured,
                schema=VERDICT_SCHEMA if mode == "json_object" else None,
            ),
            temperature=self.temperature,
            max_tokens=self.max_tokens,
            seed=self.seed,
            json_schema=VERDICT_SCHEMA if structured else None,
            score_prefix=self.templates.score_prefix,
            labels=(self.templates.anomaly_label, self.templates.normal_label),
            mode=mode if self.negotiating else "",
        )

    def cache_key(self, request: LLMRequest, sample: int, logprobs: bool = False) -> str:
        """Content address of one answer: backend, model, templates, prompt, sampling, mode."""
        prompt = hashlib.sha256(json.dumps(list(map(dict, request.messages))).encode()).hexdigest()
        sampling = {
            "temperature": request.temperature,
            "max_tokens": request.max_tokens,
            "seed": request.seed,
            "mode": request.mode or ("json_schema" if request.json_schema is not None else "text"),
            "logprobs": bool(logprobs),
            "sample": sample,
        }
        return make_key(
            NS_LLM,
            self.backend.name,
            self.backend.model,
            dict(self.backend.fingerprint),
            self.templates.digest,
            prompt,
            sampling,
        )

    async def _judge_one(
        self,
        description: SceneDescription,
        sem: asyncio.Semaphore,
        inflight: dict[str, asyncio.Task[_Answer]],
    ) -> Verdict:
        if not description.objects:
            self.stats.empty += 1
            return Verdict(
                label="normal",
                score=0.0,
                objects=(),
                raw="no objects observed: the LLM was not asked",
                backend=self.backend.name,
                model=self.backend.model,
            )
        answers = []
        for order, sample in self.variants(description):
            # mode-independent identity of this question (the prompt in free-text form)
            text_req = self.request_for(description, order, "text")
            dedup = hashlib.sha256(
                json.dumps([list(map(dict, text_req.messages)), sample]).encode()
            ).hexdigest()
            task = inflight.get(dedup)
            if task is None:
                task = asyncio.ensure_future(self._answer(description, order, sample, sem))
                inflight[dedup] = task
            else:
                self.stats.dedup_hits += 1
            answers.append(task)
        results = list(await asyncio.gather(*answers))
        verdict = self._combine(results)
        if verdict.label == "undetermined":
            self.stats.undetermined += 1
        return verdict

    def _lookup(
        self, description: SceneDescription, order: Sequence[int], sample: int
    ) -> _Answer | None:
        if self.cache is None:
            return None
        for mode, lp in self._candidates():
            key = self.cache_key(self.request_for(description, order, mode), sample, lp)
            hit = self.cache.get_json(NS_LLM, key)
            if hit is None:
                continue
            parsed = parse_answer(str(hit.get("text", "")), self.profile)
            if parsed is not None:
                self.stats.cache_hits += 1
                return _Answer(
                    parsed, hit["text"], hit.get("p_anomaly"), True, None, hit.get("model", "")
                )
        return None

    async def _answer(
        self,
        description: SceneDescription,
        order: Sequence[int],
        sample: int,
        sem: asyncio.Semaphore,
    ) -> _Answer:
        hit = self._lookup(description, order, sample)
        if hit is not None:
            return hit
        async with sem:
            for _ in range(len(MODES) + 1):
                b: Any = self.backend
                result: _Answer | object | None = None
                if self.negotiating and not b.capabilities_known and self._gate is not None:
                    async with self._gate:  # the first request teaches the mode; the rest wait
                        if not b.capabilities_known:
                            result = await self._send(description, order, sample)
                if result is None:
                    result = await self._send(description, order, sample)
                if isinstance(result, _Answer):
                    return result
            return _Answer(None, "", None, False, "the server refused every response format")

    async def _send(
        self, description: SceneDescription, order: Sequence[int], sample: int
    ) -> _Answer | object:
        request = self.request_for(description, order)
        try:
            resp: LLMResponse = await self.backend.complete(request)
        except FormatRefused as err:
            self.stats.requests += err.attempts
            self.stats.retried += err.retries
            return _RERENDER
        except BreakerOpen as err:
            self.stats.skipped_by_breaker += 1
            return _Answer(None, "", None, False, f"not asked: {err}")
        except RequestFailed as err:
            self.stats.requests += err.attempts
            self.stats.retried += err.retries
            self.stats.failed += 1
            self.stats.errors += 1
            return _Answer(None, "", None, False, str(err))
        except LLMError as err:  # a backend without request accounting (e.g. local)
            self.stats.requests += 1
            self.stats.failed += 1
            self.stats.errors += 1
            return _Answer(None, "", None, False, str(err))
        self.stats.requests += resp.attempts
        self.stats.retried += resp.retries
        parsed = parse_answer(resp.text, self.profile)
        if parsed is not None and self.cache is not None:
            lp = bool(self.backend.asks_logprobs()) if self.negotiating else False  # type: ignore[attr-defined]
            key = self.cache_key(request, sample, lp)
            self.cache.put_json(
                NS_LLM, key, {"text": resp.text, "p_anomaly": resp.p_anomaly, "model": resp.model}
            )
        return _Answer(parsed, resp.text, resp.p_anomaly, False, None, resp.model)

    def _combine(self, answers: Sequence[_Answer]) -> Verdict:
        good = [a for a in answers if a.parsed is not None]
        if not good:
            first = answers[0]
            return Verdict(
                label="undetermined",
                score=None,
                raw=first.raw,
                cached=False,
                error=first.error or "the answer could not be parsed",
                backend=self.backend.name,
                model=self.backend.model,
            )
        probs = [a.p_anomaly for a in good]
        votes = [a.parsed.label == "anomaly" for a in good if a.parsed is not None]
        if all(p is not None for p in probs):
            score = sum(p for p in probs if p is not None) / len(probs)
        else:
            score = sum(votes) / len(votes)
        label: VerdictLabel = "anomaly" if sum(votes) * 2 >= len(votes) and any(votes) else "normal"
        lead = good[0]
        assert lead.parsed is not None
        objects: tuple[ObjectVerdict, ...] = lead.parsed.objects
        raw = lead.raw
        if len(answers) > 1:
            raw = f"{raw}\n[ensemble: {sum(votes)}/{len(votes)} anomaly votes over {len(answers)} orders]"
        return Verdict(
            label=label,
            score=float(min(1.0, max(0.0, score))),
            objects=objects,
            raw=raw,
            cached=all(a.cached for a in good),
            error=None,
            backend=self.backend.name,
            model=lead.model or self.backend.model,
        )


__all__ = ["NS_LLM", "Monitor", "MonitorStats"]
