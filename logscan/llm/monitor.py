"""The LLM monitor: scene descriptions -> verdicts, deduplicated, cached and concurrent.

For each description the monitor renders the profile's prompt (and, with an
ensemble of K, K-1 more with the objects shuffled: the paper saw answers flip
with description order), asks the backend, parses the answer and combines the
variants into one :class:`Verdict` with a score in [0, 1]. Identical prompts
(consecutive frames often describe the same scene) are asked once; answers are
stored content-addressed in the cache; errors and unreadable answers are never
stored, and end as ``undetermined`` verdicts rather than exceptions.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import random
import threading
from collections.abc import Awaitable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from logscan.cache import Cache, make_key
from logscan.errors import ConfigError, LLMError
from logscan.llm.base import LLMBackend, LLMRequest, LLMResponse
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
    """What one monitor did: backend requests, cache and dedup hits, unreadable answers."""

    descriptions: int = 0
    requests: int = 0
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
        self.structured = (
            bool(getattr(backend, "structured", False)) if structured is None else structured
        )
        self.max_tokens = int(max_tokens)
        self.seed = int(seed)
        self.stats = MonitorStats()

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
        inflight: dict[str, asyncio.Task[_Answer]] = {}
        self.stats.descriptions += len(descriptions)
        return list(
            await asyncio.gather(*(self._judge_one(d, sem, inflight) for d in descriptions))
        )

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

    def request_for(self, description: SceneDescription, order: Sequence[int]) -> LLMRequest:
        """The backend request of one description in one object order."""
        return LLMRequest(
            messages=render_messages(
                self.templates, description, order=order, structured=self.structured
            ),
            temperature=self.temperature,
            max_tokens=self.max_tokens,
            seed=self.seed,
            json_schema=VERDICT_SCHEMA if self.structured else None,
            score_prefix=self.templates.score_prefix,
            labels=(self.templates.anomaly_label, self.templates.normal_label),
        )

    def cache_key(self, request: LLMRequest, sample: int) -> str:
        """Content address of one answer: backend, model, templates, prompt, sampling, schema."""
        prompt = hashlib.sha256(json.dumps(list(map(dict, request.messages))).encode()).hexdigest()
        sampling = {
            "temperature": request.temperature,
            "max_tokens": request.max_tokens,
            "seed": request.seed,
            "structured": request.json_schema is not None,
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
            request = self.request_for(description, order)
            key = self.cache_key(request, sample)
            task = inflight.get(key)
            if task is None:
                task = asyncio.ensure_future(self._answer(key, request, sem))
                inflight[key] = task
            else:
                self.stats.dedup_hits += 1
            answers.append(task)
        results = list(await asyncio.gather(*answers))
        verdict = self._combine(results)
        if verdict.label == "undetermined":
            self.stats.undetermined += 1
        return verdict

    async def _answer(self, key: str, request: LLMRequest, sem: asyncio.Semaphore) -> _Answer:
        if self.cache is not None:
            hit = self.cache.get_json(NS_LLM, key)
            if hit is not None:
                parsed = parse_answer(str(hit.get("text", "")), self.profile)
                if parsed is not None:
                    self.stats.cache_hits += 1
                    return _Answer(
                        parsed, hit["text"], hit.get("p_anomaly"), True, None, hit.get("model", "")
                    )
        async with sem:
            self.stats.requests += 1
            try:
                resp: LLMResponse = await self.backend.complete(request)
            except LLMError as err:
                self.stats.errors += 1
                return _Answer(None, "", None, False, str(err))
        parsed = parse_answer(resp.text, self.profile)
        if parsed is not None and self.cache is not None:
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
