"""``logscan llm check``: can this OpenAI-compatible endpoint serve the monitor, and how?

Lists the served models, then asks the monitor's own prompt (one small driving
scene) once per structured-output mode -- ``json_schema``, ``json_object_schema``
(llama.cpp's grammar from the schema), ``json_object`` (schema in the prompt), the
paper's free text -- with logprobs, and once with ``n = 2``.
It reports what each mode did (refused, answered, answer readable), whether
logprobs and ``n`` work, the latency, and the ``[llm]`` config to use. Where
logprobs come back it probes how the overall label can be scored from them
(:mod:`~logscan.llm.label_scoring`) and scores the scene once. The check fails
with the reason when no mode gives a readable verdict and the label cannot be
scored either.

It also measures what the scan's concurrency rests on: the server's slots
(llama.cpp's ``/props`` or ``/slots``), or else its measured capacity (two
streamed requests at once: whether the second's first token waits for the
first answer), the time to first token and the tokens per second of one
streamed answer, and the concurrency logscan will use.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import httpx

from logscan.errors import LLMError
from logscan.llm.base import BreakerOpen, RequestFailed
from logscan.llm.capabilities import MODES
from logscan.llm.label_scoring import prefill_for
from logscan.llm.monitor import Monitor
from logscan.llm.openai_compat import OpenAIBackend, is_local_url
from logscan.llm.parse import parse_answer
from logscan.llm.prompts import PromptTemplates
from logscan.records import SceneDescription, SceneObject

#: The scene every check asks about (an anomaly the paper's driving prompt should catch).
CHECK_SCENE = SceneDescription(
    (SceneObject("car", "on the road"), SceneObject("stop sign", "on a billboard")), "llm-check"
)


@dataclass
class ModeResult:
    """What one structured-output mode did."""

    mode: str
    accepted: bool = False
    readable: bool = False
    label: str = ""
    logprobs: bool | None = None
    p_anomaly: float | None = None
    latency_s: float | None = None
    error: str = ""
    kind: str = ""


@dataclass
class CheckReport:
    """The doctor's findings; ``ok`` is whether the endpoint can serve the monitor."""

    base_url: str
    model: str = ""
    models: list[str] = field(default_factory=list)
    key_sent: bool = False
    api_key_env: str | None = None
    modes: list[ModeResult] = field(default_factory=list)
    n: bool | None = None
    #: how the overall label is scored from logprobs (label_scoring), its P(anomaly) for the
    #: check scene, and what the probe found
    scoring: str | None = None
    scoring_p: float | None = None
    scoring_notes: list[str] = field(default_factory=list)
    ok: bool = False
    reason: str = ""
    notes: list[str] = field(default_factory=list)
    #: llama.cpp's slots (``None``: the server does not say), the measured capacity
    #: (1, or 2 when two answers streamed at once without waiting), one streamed answer's
    #: time to first token and tokens per second, and the concurrency logscan will use
    slots: int | None = None
    capacity: int | None = None
    ttft_s: float | None = None
    tokens_per_s: float | None = None
    concurrency: str = ""

    @property
    def best(self) -> ModeResult | None:
        return next((m for m in self.modes if m.readable), None)

    def config_toml(self) -> str:
        """The ``[llm]`` section (and its ``[llm.openai]`` table) that uses what works."""
        best = self.best
        lines = [
            "[llm]",
            'backend = "openai"',
            "",
            "[llm.openai]",
            f'base_url = "{self.base_url}"',
            f'model = "{self.model}"',
        ]
        if best is None and self.scoring_p is not None:  # no answer reads; the label scores
            best = next((m for m in self.modes if m.accepted and m.logprobs), None)
        if best is not None:
            lines.append(f'structured = "{best.mode}"')
            lines.append(f"logprobs = {'true' if best.logprobs else 'false'}")
        if self.key_sent and self.api_key_env:
            lines.append(f'api_key_env = "{self.api_key_env}"')
        if self.scoring_p is not None:
            lines.append(f"# the overall label is scored from its logprobs ({self.scoring})")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        best = self.best
        return {
            "ok": self.ok,
            "reason": self.reason,
            "base_url": self.base_url,
            "model": self.model,
            "models": self.models,
            "key_sent": self.key_sent,
            "modes": [vars(m) for m in self.modes],
            "n": self.n,
            "label_scoring": self.scoring,
            "label_scoring_p_anomaly": self.scoring_p,
            "label_scoring_notes": self.scoring_notes,
            "best_mode": best.mode if best else None,
            "latency_s": best.latency_s if best else None,
            "notes": self.notes,
            "slots": self.slots,
            "capacity": self.capacity,
            "ttft_s": self.ttft_s,
            "tokens_per_s": self.tokens_per_s,
            "concurrency": self.concurrency,
            "config": self.config_toml(),
        }


async def _models(backend: OpenAIBackend, client: httpx.AsyncClient) -> list[str]:
    """Model ids from ``GET /models``; raises :class:`LLMError` for what stops the check."""
    url = backend.transport.url("models")
    try:
        resp = await client.get(url, headers=backend.transport.headers())
    except httpx.ConnectError as err:
        raise LLMError(f"{url!r}: cannot connect: {err or type(err).__name__}") from err
    except httpx.HTTPError as err:
        raise LLMError(f"{url!r}: {type(err).__name__}: {err}") from err
    if resp.status_code in (401, 403):
        raise LLMError(
            f"{url!r}: {backend.transport.auth_cause(resp.status_code, resp.text[:200])}"
        )
    if resp.status_code >= 400:
        return []
    try:
        data = resp.json().get("data") or []
        return [str(m["id"]) for m in data if isinstance(m, dict) and "id" in m]
    except (ValueError, AttributeError, KeyError, TypeError):
        return []


async def _try_mode(
    base_url: str,
    model: str,
    api_key_env: str | None,
    mode: str,
    timeout_s: float,
    tokens: int,
    templates: PromptTemplates | None,
) -> ModeResult:
    backend = OpenAIBackend(
        base_url=base_url,
        model=model,
        api_key_env=api_key_env,
        timeout_s=timeout_s,
        max_retries=1,
        backoff_s=0.2,
        structured=mode,
        logprobs=None,
        breaker_threshold=1,
    )
    monitor = Monitor(backend, profile="driving", max_tokens=tokens, templates=templates)
    request = monitor.request_for(CHECK_SCENE, list(range(len(CHECK_SCENE.objects))), mode)
    out = ModeResult(mode)
    t0 = time.perf_counter()
    try:
        resp = await backend.complete(request)
    except RequestFailed as err:
        out.error, out.kind = str(err), err.kind
        return out
    except BreakerOpen as err:
        out.error, out.kind = str(err), "breaker"
        return out
    finally:
        await backend.aclose()
    out.latency_s = round(time.perf_counter() - t0, 3)
    out.accepted = True
    parsed = parse_answer(resp.text, "driving")
    out.readable = parsed is not None
    out.label = parsed.label if parsed is not None else ""
    out.logprobs = bool(backend.capabilities.logprobs)
    out.p_anomaly = resp.p_anomaly
    if not out.readable:
        out.error = f"answer not readable: {' '.join(resp.text.split())[:120]!r}"
    return out


async def _try_n(backend: OpenAIBackend, client: httpx.AsyncClient) -> bool | None:
    body = {
        "model": backend.model,
        "messages": [{"role": "user", "content": "Say OK."}],
        "max_tokens": 2,
        "temperature": 0.7,
        "n": 2,
    }
    try:
        resp = await client.post(
            backend.transport.url("chat/completions"),
            json=body,
            headers=backend.transport.headers(),
        )
    except httpx.HTTPError:
        return None
    if resp.status_code >= 400:  # refused (or any fault): n > 1 does not work here
        return False
    try:
        return len(resp.json().get("choices") or []) >= 2
    except (ValueError, AttributeError):
        return None


async def _try_scoring(
    report: CheckReport,
    api_key_env: str | None,
    timeout_s: float,
    templates: PromptTemplates | None,
) -> None:
    """Probe how the label can be scored from logprobs and score the check scene once."""
    accepted = next((m for m in report.modes if m.accepted and m.logprobs), None)
    backend = OpenAIBackend(
        base_url=report.base_url,
        model=report.model,
        api_key_env=api_key_env,
        timeout_s=timeout_s,
        max_retries=1,
        backoff_s=0.2,
        structured=accepted.mode if accepted else "text",
        logprobs=True,
    )
    try:
        report.scoring = await backend.ensure_scoring()
        report.scoring_notes = [
            n.removeprefix("label scoring probe: ") for n in backend.capabilities.notes
        ]
        if report.scoring == "none":
            return
        monitor = Monitor(backend, profile="driving", templates=templates)
        request = monitor.request_for(CHECK_SCENE, list(range(len(CHECK_SCENE.objects))), "text")
        prefill, labels = prefill_for("", request.score_prefix, request.labels)
        score = await backend.score(request.messages, prefill, labels)
        report.scoring_p = score.p_anomaly
        if score.error:
            report.scoring_notes.append(score.error)
    finally:
        await backend.aclose()


async def check_endpoint(
    base_url: str,
    model: str = "",
    *,
    api_key_env: str | None = "OPENAI_API_KEY",
    timeout_s: float = 60.0,
    max_tokens: int = 512,
    templates: PromptTemplates | None = None,
) -> CheckReport:
    """Run every check against ``base_url`` (see the module docstring).

    ``templates``: the prompt to ask (default: the shipped driving prompt, so the
    latency is the monitor's).
    """
    base_url = base_url.rstrip("/")
    probe = OpenAIBackend(base_url=base_url, model=model or "?", api_key_env=api_key_env)
    report = CheckReport(base_url, api_key_env=api_key_env, key_sent=probe.has_key())
    if not report.key_sent and not is_local_url(base_url):
        report.notes.append("no API key set, and the endpoint is not local")
    async with httpx.AsyncClient(timeout=httpx.Timeout(timeout_s)) as client:
        try:
            report.models = await _models(probe, client)
        except LLMError as err:
            report.reason = str(err)
            return report
        if not model:
            if len(report.models) == 1:
                model = report.models[0]
            else:
                served = ", ".join(report.models) or "none listed"
                report.reason = f"choose a model with --model (served: {served})"
                return report
        elif report.models and model not in report.models:
            report.notes.append(f"model {model!r} is not in /models ({', '.join(report.models)})")
        report.model = model
        for mode in MODES:
            result = await _try_mode(
                base_url, model, api_key_env, mode, timeout_s, max_tokens, templates
            )
            report.modes.append(result)
            if result.kind in ("auth", "model", "not_found", "connect"):  # no mode can do better
                report.reason = result.error
                return report
        probe.model = model
        report.n = await _try_n(probe, client)
    if any(m.logprobs for m in report.modes):
        await _try_scoring(report, api_key_env, timeout_s, templates)
    if report.best is not None or any(m.accepted for m in report.modes):
        await _try_capacity(report, api_key_env, timeout_s, max_tokens, templates)
    best = report.best
    if best is None and report.scoring_p is None:
        report.reason = "no response format gave a readable verdict: " + "; ".join(
            f"{m.mode}: {m.error}" for m in report.modes
        )
        if report.scoring:
            report.reason += f"; label scoring ({report.scoring}): " + (
                "; ".join(report.scoring_notes) or "not available"
            )
    else:
        report.ok = True
    return report


async def _try_capacity(
    report: CheckReport,
    api_key_env: str | None,
    timeout_s: float,
    tokens: int,
    templates: PromptTemplates | None,
    concurrency: int = 8,
) -> None:
    """Slots or measured capacity, time to first token, tokens/s, the concurrency to use."""
    import asyncio

    mode = next((m.mode for m in report.modes if m.accepted), "text")
    backend = OpenAIBackend(
        base_url=report.base_url,
        model=report.model,
        api_key_env=api_key_env,
        timeout_s=timeout_s,
        max_retries=0,
        structured=mode,
        logprobs=False,
        adaptive=False,
        concurrency=2,
    )
    monitor = Monitor(backend, profile="driving", max_tokens=tokens, templates=templates)
    request = monitor.request_for(CHECK_SCENE, list(range(len(CHECK_SCENE.objects))), mode)
    try:
        report.slots = await backend.transport.probe_slots()
        try:
            await backend.complete(request)
        except (RequestFailed, BreakerOpen) as err:
            report.notes.append(f"capacity not measured: {err}")
            return
        one = backend.records[-1]
        got = await asyncio.gather(
            backend.complete(request), backend.complete(request), return_exceptions=True
        )
        pair = backend.records[-2:]
        failed = [g for g in got if isinstance(g, BaseException)]
        interrupted = any(r.outcome == "interrupted" for r in pair)
        if failed and not interrupted:  # a fault, not what two at once tell about the server
            report.notes.append(f"capacity not measured: {failed[0]}")
            return
        two = [g for g in got if not isinstance(g, BaseException)]
        if interrupted:
            report.notes.append(
                "the server cut an answer short when a second request arrived "
                "(llama-cpp-python does): one request at a time"
            )
        if one.ttft_s is not None:
            report.ttft_s = round(one.ttft_s, 3)
        gen = one.total_s - (one.ttft_s or 0.0)
        if one.completion_tokens and gen > 0:
            report.tokens_per_s = round(one.completion_tokens / gen, 1)
        firsts = sorted(r.ttft_s if r.ttft_s is not None else r.total_s for r in pair)
        alone = one.ttft_s if one.ttft_s is not None else one.total_s
        queued = firsts[1] > 2.0 * alone + max(0.05, 0.25 * one.total_s)
        cut = any(r.outcome == "interrupted" for r in pair) or len(two) < 2
        report.capacity = 1 if queued or cut else 2
    finally:
        await backend.aclose()
    if report.slots is not None:
        report.concurrency = f"{min(report.slots, concurrency)} (the server's slots; at most [llm] concurrency = {concurrency})"
    elif report.capacity == 1:
        report.concurrency = "1 (adaptive: the server answers one request at a time)"
    else:
        report.concurrency = (
            f"adaptive: from 1 up to [llm] concurrency = {concurrency} while answers come as fast"
        )


__all__ = ["CHECK_SCENE", "CheckReport", "ModeResult", "check_endpoint"]
