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

Where the server returns logprobs, an answer that cannot be parsed (or whose
own token stream held no label) has its overall label scored
(:mod:`~logscan.llm.label_scoring`): the answer is prefilled up to the label
line and the label words' probabilities are read from one token's top
logprobs; the written label wins where there is one, P(anomaly) is the score.
Samples of one prompt (an ensemble at temperature > 0 whose orders coincide)
go in one request with ``n`` where the server honours it. Counters and
:meth:`Monitor.capabilities` say what was used.

A server backend's requests for one description (the answer, its retries and
its label scoring) go under one lease of the endpoint's concurrency
(``backend.slot()``), granted in the order the descriptions were given: a
caller that orders them (most uncertain first) is asked in that order. With a
:class:`~logscan.llm.budget.BudgetMeter` (:attr:`Monitor.budget`) a
description is sent only while the budget lasts; the rest end
``undetermined`` with ``error`` starting :data:`NOT_ASKED_BUDGET`.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import random
from collections.abc import AsyncIterator, Callable, Sequence
from typing import Any

from logscan.cache import Cache
from logscan.errors import ConfigError, LLMError
from logscan.llm.answer_cache import NS_LLM, StoredAnswer, answer_key
from logscan.llm.answers import Answer, MonitorStats, combine, run_sync, scored_note, with_label
from logscan.llm.base import (
    BreakerOpen,
    FormatRefused,
    LLMBackend,
    LLMRequest,
    LLMResponse,
    NegotiatingBackend,
    RequestFailed,
)
from logscan.llm.budget import BudgetMeter
from logscan.llm.capabilities import DEFAULT_TTL_S, MODES, Capabilities, recall, remember
from logscan.llm.label_scoring import LABEL_THRESHOLD, LabelScore, prefill_for
from logscan.llm.parse import ParsedAnswer, parse_answer
from logscan.llm.prompts import (
    PROFILES,
    VERDICT_SCHEMA,
    PromptTemplates,
    bounded_schema,
    load_templates,
    render_messages,
)
from logscan.llm.streaming import REQUEST_TAG
from logscan.records import SceneDescription, Verdict

#: How the error of a description the budget left unasked begins.
NOT_ASKED_BUDGET = "not asked: the LLM budget"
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
        #: When set, descriptions are sent only while it lasts (see the module docstring).
        self.budget: BudgetMeter | None = None
        #: When set, called as each description's verdict is ready (a scan's progress).
        self.on_verdict: Callable[[], None] | None = None
        self._gate: asyncio.Lock | None = None
        self._probe: asyncio.Lock | None = None
        self._caps_loaded = False
        self._caps_seen: Capabilities | None = None

    # -- public -------------------------------------------------------------
    def judge(self, descriptions: Sequence[SceneDescription]) -> list[Verdict]:
        """One verdict per description, in order (synchronous wrapper of :meth:`judge_many`)."""

        async def run() -> list[Verdict]:
            try:
                return await self.judge_many(descriptions)
            finally:
                await self.backend.aclose()

        return run_sync(run())

    async def judge_many(self, descriptions: Sequence[SceneDescription]) -> list[Verdict]:
        """Judge all descriptions concurrently (at most ``concurrency`` backend calls at once)."""
        sem = asyncio.Semaphore(self.concurrency)
        self._gate = asyncio.Lock()
        self._probe = asyncio.Lock()
        self._load_capabilities()
        inflight: dict[str, asyncio.Task[list[Answer]]] = {}
        self.stats.descriptions += len(descriptions)

        async def one(d: SceneDescription) -> Verdict:
            verdict = await self._judge_one(d, sem, inflight)
            if self.on_verdict is not None:
                self.on_verdict()
            return verdict

        try:
            return list(await asyncio.gather(*(one(d) for d in descriptions)))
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
        out["label_scored"] = self.stats.label_scored
        out["label_outside_top_k"] = self.stats.label_outside_top_k
        out["concurrency"] = self.backend.concurrency()  # type: ignore[attr-defined]
        if not self.backend.capabilities_known:  # type: ignore[attr-defined]
            out["learned_from"] = "not learned (no request answered)"
        return out

    def records(self) -> list[Any]:
        """Every request the backend sent (``RequestRecord``); empty for an embedded backend."""
        return list(self.backend.records) if self.negotiating else []  # type: ignore[attr-defined]

    def mode(self) -> str:
        """The structured-output mode prompts are rendered for now."""
        if not self.structured:
            return "text"
        if self.negotiating:
            mode: str = self.backend.capabilities.mode  # type: ignore[attr-defined]
            return mode
        return "json_schema"

    # -- capabilities, remembered per endpoint and model --------------------
    def _load_capabilities(self) -> None:
        if self.negotiating and self.cache is not None and not self._caps_loaded:
            self._caps_loaded = True
            self._caps_seen = recall(self.cache, self.backend, self.capabilities_ttl_s)

    def _store_capabilities(self) -> None:
        if self.negotiating and self.cache is not None:
            remember(self.cache, self.backend, self._caps_seen)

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
        schema = VERDICT_SCHEMA
        if mode == "json_object_schema":  # a grammar: bounded, so that the answer ends in time
            schema = bounded_schema(len(description.objects), self.max_tokens)
        return LLMRequest(
            messages=render_messages(
                self.templates,
                description,
                order=order,
                structured=structured,
                schema=VERDICT_SCHEMA if mode.startswith("json_object") else None,
            ),
            temperature=self.temperature,
            max_tokens=self.max_tokens,
            seed=self.seed,
            json_schema=schema if structured else None,
            score_prefix=self.templates.score_prefix,
            labels=(self.templates.anomaly_label, self.templates.normal_label),
            mode=mode if self.negotiating else "",
        )

    def cache_key(self, request: LLMRequest, sample: int, logprobs: bool = False) -> str:
        """Content address of one answer (:func:`~logscan.llm.answer_cache.answer_key`)."""
        return answer_key(self.backend, self.templates.digest, request, sample, logprobs)

    async def _judge_one(
        self,
        description: SceneDescription,
        sem: asyncio.Semaphore,
        inflight: dict[str, asyncio.Task[list[Answer]]],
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
        groups: dict[tuple[int, ...], list[int]] = {}
        for order, sample in self.variants(description):
            groups.setdefault(tuple(order), []).append(sample)
        tasks = []
        for key, samples in groups.items():
            order = list(key)
            uniq = list(dict.fromkeys(samples))
            self.stats.dedup_hits += len(samples) - len(uniq)
            # mode-independent identity of this question (the prompt in free-text form)
            text_req = self.request_for(description, order, "text")
            dedup = hashlib.sha256(
                json.dumps([list(map(dict, text_req.messages)), uniq]).encode()
            ).hexdigest()
            task = inflight.get(dedup)
            if task is None:
                task = asyncio.ensure_future(self._answer(description, order, uniq, sem))
                inflight[dedup] = task
            else:
                self.stats.dedup_hits += len(samples)
            tasks.append((task, samples, uniq))
        results: list[Answer] = []
        for task, samples, uniq in tasks:
            got = dict(zip(uniq, await task, strict=True))
            results += [got[s] for s in samples]
        verdict = combine(results, self.backend.name, self.backend.model)
        if verdict.label == "undetermined":
            self.stats.undetermined += 1
        return verdict

    def _lookup(
        self, description: SceneDescription, order: Sequence[int], sample: int
    ) -> Answer | None:
        if self.cache is None:
            return None
        for mode, lp in self._candidates():
            key = self.cache_key(self.request_for(description, order, mode), sample, lp)
            hit = self.cache.get_json(NS_LLM, key)
            if hit is None:
                continue
            got = StoredAnswer.from_entry(hit)
            text, scored, p = got.text, got.scored, got.p_anomaly
            parsed = parse_answer(text, self.profile)
            if parsed is None and scored and got.label in ("anomaly", "normal"):
                parsed = self._scored_parse(text, got.label)
            if parsed is not None:
                self.stats.cache_hits += 1
                raw = f"{text}\n{scored_note(scored, p)}" if scored and p is not None else text
                return Answer(parsed, raw, p, True, None, got.model, scored)
        return None

    def _scored_parse(self, text: str, label: str) -> ParsedAnswer:
        """The answer with its scored ``label`` (per-object blocks kept where they read)."""
        t = self.templates
        word = t.anomaly_label if label == "anomaly" else t.normal_label
        parsed = with_label(text, t.score_prefix, word, self.profile)
        return ParsedAnswer(label, parsed.objects if parsed is not None else ())  # type: ignore[arg-type]

    async def _score(self, request: LLMRequest, text: str) -> LabelScore | None:
        """Score the overall label after the answer ``text``; ``None`` where it cannot be."""
        b: Any = self.backend
        if b.capabilities.scoring is None and self._probe is not None:
            async with self._probe:  # probed once; the other answers wait for the outcome
                if b.capabilities.scoring is None:
                    before, start, tag = b.stats.attempts, len(b.records), REQUEST_TAG.get()
                    await b.ensure_scoring()
                    # other descriptions' requests sent meanwhile are theirs, not the probe's
                    others = sum(r.tag != tag for r in b.records[start:])
                    self.stats.probe_requests += b.stats.attempts - before - others
                    self.stats.requests += b.stats.attempts - before - others
        if b.capabilities.scoring in (None, "none"):
            return None
        prefill, labels = prefill_for(text, request.score_prefix, request.labels)
        score: LabelScore = await b.score(request.messages, prefill, labels)
        self.stats.requests += score.attempts
        self.stats.retried += score.retries
        return score

    async def _answer(
        self,
        description: SceneDescription,
        order: Sequence[int],
        samples: Sequence[int],
        sem: asyncio.Semaphore,
    ) -> list[Answer]:
        """The answers of one object order, one per (distinct) sample index."""
        got: dict[int, Answer] = {}
        todo = []
        for s in samples:
            hit = self._lookup(description, order, s)
            if hit is None:
                todo.append(s)
            else:
                got[s] = hit
        if todo:
            tag = f"{description.digest()}/{hashlib.sha256(repr(list(order)).encode()).hexdigest()[:8]}"
            async with self._lease(sem):
                if self.budget is not None and not self.budget.take():
                    self.stats.not_asked_budget += 1
                    miss = Answer(
                        None,
                        "",
                        None,
                        False,
                        f"{NOT_ASKED_BUDGET} ({self.budget.budget}) was spent",
                    )
                    got.update((s, miss) for s in todo)
                    return [got[s] for s in samples]
                b: Any = self.backend
                start = len(b.records) if self.negotiating else 0
                token = REQUEST_TAG.set(tag)
                before = self.stats.requests
                try:
                    while todo:  # several samples in one request (n) where the server honours it
                        answers = await self._ask(description, order, todo)
                        got.update(zip(todo, answers, strict=False))
                        todo = todo[len(answers) :]
                finally:
                    REQUEST_TAG.reset(token)
                    if self.budget is not None:
                        sent = (
                            sum(r.tag == tag for r in b.records[start:])
                            if self.negotiating
                            else self.stats.requests - before
                        )
                        self.budget.done(sent)
        return [got[s] for s in samples]

    @contextlib.asynccontextmanager
    async def _lease(self, sem: asyncio.Semaphore) -> AsyncIterator[None]:
        """The endpoint's lease for one description (a server backend), else the monitor's own
        semaphore (an embedded backend)."""
        if self.negotiating:
            async with self.backend.slot():  # type: ignore[attr-defined]
                yield
        else:
            async with sem:
                yield

    async def _ask(
        self, description: SceneDescription, order: Sequence[int], samples: Sequence[int]
    ) -> list[Answer]:
        for _ in range(len(MODES) + 1):
            b: Any = self.backend
            result: list[Answer] | object | None = None
            if self.negotiating and not b.capabilities_known and self._gate is not None:
                async with self._gate:  # the first request teaches the mode; the rest wait
                    if not b.capabilities_known:
                        result = await self._send(description, order, samples[:1])
            if result is None:
                result = await self._send(description, order, samples)
            if isinstance(result, list):
                return result
        return [Answer(None, "", None, False, "the server refused every response format")]

    async def _send(
        self, description: SceneDescription, order: Sequence[int], samples: Sequence[int]
    ) -> list[Answer] | object:
        request = self.request_for(description, order)
        n = len(samples) if self.negotiating and self.temperature > 0 else 1
        try:
            if n > 1:
                resps: list[LLMResponse] = await self.backend.complete_n(request, n)  # type: ignore[attr-defined]
                self.stats.n_requests += 1
            else:
                resps = [await self.backend.complete(request)]
        except FormatRefused as err:
            self.stats.requests += err.attempts
            self.stats.retried += err.retries
            return _RERENDER
        except BreakerOpen as err:
            self.stats.skipped_by_breaker += 1
            return [Answer(None, "", None, False, f"not asked: {err}")]
        except RequestFailed as err:
            self.stats.requests += err.attempts
            self.stats.retried += err.retries
            self.stats.failed += 1
            self.stats.errors += 1
            return [Answer(None, "", None, False, str(err))]
        except LLMError as err:  # a backend without request accounting (e.g. local)
            self.stats.requests += 1
            self.stats.failed += 1
            self.stats.errors += 1
            return [Answer(None, "", None, False, str(err))]
        return [await self._finish(request, r, s) for r, s in zip(resps, samples, strict=False)]

    async def _finish(self, request: LLMRequest, resp: LLMResponse, sample: int) -> Answer:
        """Read one answer: parse it, score its label where it needs it, cache what reads."""
        self.stats.requests += resp.attempts
        self.stats.retried += resp.retries
        parsed = parse_answer(resp.text, self.profile)
        p, scored, note = resp.p_anomaly, "", ""
        if self.negotiating and (parsed is None or p is None):
            score = await self._score(request, resp.text)
            if score is not None and score.p_anomaly is not None:
                p, scored = score.p_anomaly, score.method
                self.stats.label_scored += 1
                if parsed is None:
                    label = "anomaly" if p >= LABEL_THRESHOLD else "normal"
                    parsed = self._scored_parse(resp.text, label)
            elif score is not None:
                self.stats.label_outside_top_k += int(score.outside_top_k)
                note = score.error
        if parsed is not None and self.cache is not None:
            lp = bool(self.backend.asks_logprobs()) if self.negotiating else False  # type: ignore[attr-defined]
            key = self.cache_key(request, sample, lp)
            stored = StoredAnswer(
                resp.text, p, resp.model, scored, parsed.label if scored else None
            )
            self.cache.put_json(NS_LLM, key, stored.entry())
        raw = f"{resp.text}\n{scored_note(scored, p)}" if scored and p is not None else resp.text
        return Answer(parsed, raw, p, False, None, resp.model, scored, note)


__all__ = ["NS_LLM", "Monitor", "MonitorStats"]
