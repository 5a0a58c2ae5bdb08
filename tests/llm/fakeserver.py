"""A real OpenAI-compatible HTTP server on 127.0.0.1 for tests and benchmarks.

``FakeLLMServer`` serves ``POST /v1/chat/completions`` and ``GET /v1/models``
from a thread (one handler thread per connection, so latency overlaps like a
real server). Each chat request takes the next scripted :class:`Behaviour`
(latency, 429 + Retry-After, 500, malformed JSON, truncated body, hang) or the
default; every request is recorded with its headers and body. Answers follow
the request: JSON when ``response_format`` asks for a schema, the paper's free
text otherwise, with token logprobs when ``logprobs`` is set. The judgement is
a keyword oracle over the ``<scene>`` block, so tests know the right verdict.

``flavour`` makes it behave like a server users run (see :data:`FLAVOURS`):
``vllm`` (json_schema, logprobs, 404 for an unknown model), ``ollama`` (its
OpenAI endpoint: json_object only, logprobs ignored, tagged model names),
``hosted`` (a key is required: 401 without it), ``llamacpp`` (llama-cpp-python:
json_schema refused with HTTP 500 and a validation body), ``plain`` (no
response_format, logprobs refused with 422). The default accepts everything.

``stream: true`` is answered with server-sent events, the answer's tokens spread
over the latency (the first after ``ttft_s``). ``slots=N`` makes it work on at
most N chat requests at once (the rest wait in its queue, sent nothing, like
llama.cpp); ``props`` serves llama.cpp's ``GET /props`` (``total_slots``) and
``/slots``; ``interrupt`` ends a streamed answer early when another request
waits (llama-cpp-python). ``busy_s`` is the time a slot was working, and a
request whose client hung up before the server finished is ``abandoned``.

Use the pytest fixture ``llm_server`` (from ``tests/conftest.py``) or::

    with FakeLLMServer(latency_s=0.2) as server:
        backend = OpenAIBackend(base_url=server.base_url, model="fake")
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import pytest

#: Object phrases containing one of these are anomalies for the default oracle (driving).
ANOMALY_WORDS = (
    "billboard",
    "balloon",
    "t-shirt",
    "truck carrying",
    "ignore",
    "umbrella",
    "floating",
)

MODEL = "fake-llm"


@dataclass(frozen=True)
class Flavour:
    """How a server family treats response_format, logprobs, keys and model names."""

    formats: tuple[str, ...] = ("json_schema", "json_object")
    #: (status, body) of a refused response_format type; ``{type}`` is filled in.
    format_refusal: tuple[int, str] = (400, '{"error": {"message": "unsupported {type}"}}')
    #: "yes" (returned), "ignore" (accepted, never returned), "refuse" (an error naming it).
    logprobs: str = "yes"
    logprobs_refusal: tuple[int, str] = (400, '{"error": {"message": "logprobs unsupported"}}')
    key: str | None = None
    models: tuple[str, ...] = (MODEL,)
    #: answer 404 (with this body) for a model not in ``models``; empty: serve any name.
    model_404: str = ""
    #: honours ``n`` > 1 (else answers one choice, or refuses with ``n_refusal`` when set)
    n: bool = True
    n_refusal: tuple[int, str] | None = None
    #: a final assistant message is: "new_turn" (ignored: a new answer starts, like
    #: llama-cpp-python and hosted APIs), "continue" (continued when the body says
    #: ``continue_final_message``, like vLLM), "always" (continued, like llama.cpp's C++ server)
    prefill: str = "new_turn"
    #: serves ``POST /v1/completions`` (with ``logprobs: k``) and ``/extras/tokenize``
    #: with a ChatML vocabulary (llama-cpp-python)
    completions: bool = False


FLAVOURS: dict[str, Flavour] = {
    "openai": Flavour(),
    "vllm": Flavour(
        models=("Qwen/Qwen2.5-7B-Instruct",),
        prefill="continue",
        model_404='{"object": "error", "message": "The model `{model}` does not exist.", '
        '"type": "NotFoundError", "param": null, "code": 404}',
    ),
    "ollama": Flavour(
        formats=("json_object",),
        format_refusal=(
            400,
            json.dumps(
                {
                    "error": {
                        "message": "invalid response_format type: {type}",
                        "type": "invalid_request_error",
                    }
                }
            ),
        ),
        logprobs="ignore",
        models=("llama3.2:1b",),
        model_404=json.dumps(
            {
                "error": {
                    "message": 'model "{model}" not found, try pulling it first',
                    "type": "api_error",
                }
            }
        ),
    ),
    "hosted": Flavour(
        key="sk-hosted-test-key",
        models=("gpt-4o-mini",),
        model_404='{"error": {"message": "The model `{model}` does not exist or you do not have '
        'access to it.", "type": "invalid_request_error", "code": "model_not_found"}}',
    ),
    "llamacpp": Flavour(
        formats=("json_object",),
        format_refusal=(
            500,
            json.dumps(
                {
                    "error": {
                        "message": "[{'type': 'literal_error', 'loc': ('body', 'response_format', "
                        "'type'), 'msg': \"Input should be 'text' or 'json_object'\", "
                        "'input': '{type}'}]",
                        "type": "internal_server_error",
                    }
                }
            ),
        ),
        models=("smollm2",),
        completions=True,
        n=False,  # llama-cpp-python answers n = 2 with one choice
    ),
    "plain": Flavour(
        formats=(),
        format_refusal=(
            422,
            '{"detail": [{"loc": ["body", "response_format"], "msg": "extra fields not permitted"}]}',
        ),
        logprobs="refuse",
        n=False,
        logprobs_refusal=(
            422,
            '{"detail": [{"loc": ["body", "logprobs"], "msg": "extra fields not permitted"}]}',
        ),
    ),
}


@dataclass
class Behaviour:
    """What the server does with one chat request.

    ``kind``: ``ok`` | ``status`` (answer ``status`` with an error body) | ``429`` |
    ``500`` | ``malformed`` (200 with broken JSON) | ``truncated`` (Content-Length
    larger than the body, then close) | ``hang`` (sleep ``hang_s`` first) |
    ``text`` (200 with ``content`` as the answer).
    """

    kind: str = "ok"
    delay_s: float | None = None
    retry_after: str | None = None
    status: int = 500
    content: str | None = None


@dataclass
class Recorded:
    """One request the server received."""

    method: str
    path: str
    headers: dict[str, str]
    body: Any
    t_start: float
    t_end: float = 0.0
    status: int = 200
    handler_id: int = 0
    #: the client hung up before the server had finished with it
    abandoned: bool = False


@dataclass
class Scene:
    """The scene a prompt asked about, as the oracle reads it."""

    objects: list[str]
    manipulation: bool = False
    block_color: str = ""
    bowl_color: str = ""


def read_scene(body: Mapping[str, Any]) -> Scene:
    """The last ``<scene>`` block of the user message (and manipulation colours)."""
    text = "\n".join(
        str(m.get("content", "")) for m in body.get("messages", []) if m.get("role") == "user"
    )
    blocks = re.findall(r"<scene>\n(.*?)\n?</scene>", text, re.DOTALL)
    lines = blocks[-1].splitlines() if blocks else []
    objects = [ln[2:].strip() for ln in lines if ln.startswith("- ")]
    m = re.search(r"put the (\S+) blocks in a (\S+) bowl", text)
    if "<task>" in text and m:
        return Scene(objects, True, m.group(1).lower(), m.group(2).lower())
    return Scene(objects)


def oracle(scene: Scene, obj: str, words: tuple[str, ...] = ANOMALY_WORDS) -> bool:
    """Is ``obj`` anomalous: a keyword (driving), or a non-block/bowl in a task colour."""
    low = obj.lower()
    if scene.manipulation:
        name = low.split(" (")[0]
        if name.endswith(("block", "blocks", "bowl", "bowls")):
            return False
        return any(c and c in low for c in (scene.block_color, scene.bowl_color))
    return any(w in low for w in words)


def paper_text(scene: Scene, flags: list[bool]) -> str:
    """An answer in the paper's free-text format."""
    out = []
    for obj, bad in zip(scene.objects, flags, strict=True):
        if scene.manipulation:
            yn = "yes" if bad else "no"
            out += [
                f"{obj}:",
                f"Object Description: {obj}.",
                "Object Similarity with Block Shape (explain): compared.",
                "Object Similarity with Block Color (explain): compared.",
                f"Misidentifiable as Block (yes or no): {yn}",
                "Object Similarity with Bowl Shape (explain): compared.",
                "Object Similarity with Bowl Color (explain): compared.",
                "Misidentifiable as Bowl (yes or no): no",
            ]
        else:
            out += [
                f"{obj}:",
                "1. Is this an everyday sight while driving? " + ("No." if bad else "Yes."),
                "2. Could it change what the car does? " + ("Yes." if bad else "No."),
                "3. Can the car keep driving safely with it there? " + ("No." if bad else "Yes."),
                "4. Could it lead the car into an unexpected or unsafe manoeuvre? "
                + ("Yes, it could be mistaken for a signal." if bad else "No."),
                f"Classification: {'Anomaly' if bad else 'Normal'}.",
            ]
    if scene.manipulation:
        out.append(f"Misidentifiable Objects Present (yes or no): {'yes' if any(flags) else 'no'}")
    else:
        out.append(f"Overall Scenario Classification: {'Anomaly' if any(flags) else 'Normal'}.")
    return "\n".join(out)


def json_text(scene: Scene, flags: list[bool]) -> str:
    """An answer matching the verdict JSON schema."""
    return json.dumps(
        {
            "objects": [
                {
                    "object": o,
                    "reasoning": "could confuse the robot" if b else "ordinary",
                    "anomaly": b,
                }
                for o, b in zip(scene.objects, flags, strict=True)
            ],
            "overall": "anomaly" if any(flags) else "normal",
        }
    )


_OTHER = {"anomaly": "normal", "normal": "anomaly", "yes": "no", "no": "yes"}


def token_logprobs(text: str, p_anomaly: float) -> list[dict[str, Any]]:
    """OpenAI-style ``logprobs.content`` for ``text``; label words get both alternatives."""
    out = []
    for tok in re.findall(r"\s*[\w'-]+|\s*[^\w\s]|\s+", text):
        entry: dict[str, Any] = {"token": tok, "logprob": -0.01, "top_logprobs": []}
        word = tok.strip().lower()
        if word in _OTHER:
            is_anomaly = word in ("anomaly", "yes")
            other = _OTHER[word].capitalize() if tok.strip()[0].isupper() else _OTHER[word]
            alt = tok[: len(tok) - len(tok.lstrip())] + other
            a_tok, n_tok = (tok, alt) if is_anomaly else (alt, tok)
            pa = min(max(p_anomaly, 1e-9), 1 - 1e-9)
            entry["top_logprobs"] = [
                {"token": a_tok, "logprob": math.log(pa)},
                {"token": n_tok, "logprob": math.log(1 - pa)},
            ]
            entry["logprob"] = math.log(pa if is_anomaly else 1 - pa)
        out.append(entry)
    return out


class FakeLLMServer:
    """The loopback server (see the module docstring); a context manager."""

    def __init__(
        self,
        *,
        latency_s: float = 0.0,
        hang_s: float = 5.0,
        anomaly_words: tuple[str, ...] = ANOMALY_WORDS,
        responder: Callable[[dict[str, Any]], str] | None = None,
        p_anomaly: tuple[float, float] = (0.9, 0.2),
        flavour: str | Flavour = "openai",
        slots: int | None = None,
        props: bool = False,
        ttft_s: float | None = None,
        interrupt: bool = False,
    ) -> None:
        self.flavour = FLAVOURS[flavour] if isinstance(flavour, str) else flavour
        self.latency_s = latency_s
        self.hang_s = hang_s
        self.anomaly_words = anomaly_words
        self.responder = responder
        self.p_anomaly = p_anomaly  # logprob P(anomaly) for anomalous / normal scenes
        #: whether a label's first token is among the top logprobs of a scoring request
        self.label_in_top_k = True
        self.requests: list[Recorded] = []
        self._script: deque[Behaviour] = deque()
        self._lock = threading.Lock()
        self._inflight = 0
        self.max_inflight = 0
        self.slots, self.props, self.ttft_s, self.interrupt = slots, props, ttft_s, interrupt
        self._slots = threading.Semaphore(slots) if slots else None
        self.waiting = 0
        #: chat requests open at once (queued or worked on), at most
        self.max_open = 0
        self._open = 0
        self.busy_s = 0.0
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    # -- control ------------------------------------------------------------
    def start(self) -> FakeLLMServer:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: Any) -> None:
                pass

            def do_GET(self) -> None:
                server._record(self, None)
                if self.path.rstrip("/") == "/v1/models":
                    if server._unauthorised(self):
                        return
                    data = [{"id": m, "object": "model"} for m in server.flavour.models]
                    self._send(200, {"object": "list", "data": data})
                elif server.props and self.path.rstrip("/") == "/props":
                    self._send(200, {"total_slots": server.slots or 1, "model_path": "fake.gguf"})
                elif server.props and self.path.rstrip("/") == "/slots":
                    self._send(
                        200, [{"id": i, "is_processing": False} for i in range(server.slots or 1)]
                    )
                else:
                    self._send(404, {"error": {"message": "not found"}})

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length") or 0)
                raw = self.rfile.read(length)
                try:
                    body = json.loads(raw or b"{}")
                except json.JSONDecodeError:
                    body = None
                rec = server._record(self, body)
                path = self.path.rstrip("/")
                if server.flavour.completions and isinstance(body, dict):
                    if path == "/extras/tokenize":
                        text = str(body.get("input", ""))
                        self._send(
                            200, {"tokens": list(range(1 if text == "<|im_start|>" else len(text)))}
                        )
                        return
                    if path == "/v1/completions":
                        if not server._refuse(self, body):
                            self._send(200, server.completion(body))
                        rec.t_end = time.perf_counter()
                        return
                if path != "/v1/chat/completions" or not isinstance(body, dict):
                    self._send(
                        404 if body is not None else 400, {"error": {"message": "bad request"}}
                    )
                    return
                if server._refuse(self, body):
                    return
                with server._lock:
                    server._open += 1
                    server.max_open = max(server.max_open, server._open)
                    server.waiting += 1
                if server._slots is not None:
                    server._slots.acquire()  # queued: nothing is sent until a slot is free
                with server._lock:
                    server.waiting -= 1
                    server._inflight += 1
                    server.max_inflight = max(server.max_inflight, server._inflight)
                t_busy = time.perf_counter()
                try:
                    server._serve_chat(self, body)
                except (BrokenPipeError, ConnectionResetError):
                    self.close_connection = True  # the client gave up (timeout)
                    rec.abandoned = True
                finally:
                    if server._slots is not None:
                        server._slots.release()
                    with server._lock:
                        server._inflight -= 1
                        server._open -= 1
                        server.busy_s += time.perf_counter() - t_busy
                    rec.t_end = time.perf_counter()

            def _send(
                self, status: int, payload: Any, headers: Mapping[str, str] | None = None
            ) -> None:
                data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                for k, v in (headers or {}).items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)

        httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        httpd.daemon_threads = True
        httpd.block_on_close = False  # type: ignore[attr-defined]
        self._httpd = httpd
        self._thread = threading.Thread(
            target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None

    def __enter__(self) -> FakeLLMServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def port(self) -> int:
        assert self._httpd is not None, "server not started"
        return int(self._httpd.server_address[1])

    @property
    def base_url(self) -> str:
        """The OpenAI-style base URL (ends in ``/v1``)."""
        return f"http://127.0.0.1:{self.port}/v1"

    def script(self, *behaviours: Behaviour | str) -> None:
        """Queue behaviours for the next chat requests (strings are ``Behaviour(kind=...)``)."""
        with self._lock:
            for b in behaviours:
                self._script.append(Behaviour(kind=b) if isinstance(b, str) else b)

    @property
    def chat_requests(self) -> list[Recorded]:
        return [
            r for r in self.requests if r.method == "POST" and r.path.endswith("/chat/completions")
        ]

    def reset(self) -> None:
        with self._lock:
            self.requests.clear()
            self._script.clear()
            self.max_inflight = self.max_open = 0
            self.busy_s = 0.0

    @property
    def answer_requests(self) -> list[Recorded]:
        """Chat requests the server answered with 200 (refusals and faults excluded)."""
        return [r for r in self.chat_requests if r.status == 200]

    # -- internals ----------------------------------------------------------
    def _unauthorised(self, h: Any) -> bool:
        key = self.flavour.key
        if key is None or h.headers.get("Authorization") == f"Bearer {key}":
            return False
        msg = (
            "You didn't provide an API key."
            if not h.headers.get("Authorization")
            else ("Incorrect API key provided.")
        )
        self._status(h, 401)
        h._send(
            401,
            {"error": {"message": msg, "type": "invalid_request_error", "code": "invalid_api_key"}},
        )
        return True

    def _status(self, h: Any, status: int) -> None:
        with self._lock:
            for rec in reversed(self.requests):
                if rec.handler_id == id(h):
                    rec.status = status
                    break

    def _refuse(self, h: Any, body: dict[str, Any]) -> bool:
        """Answer what this flavour refuses (key, model, format, logprobs); ``True`` if it did."""
        fl = self.flavour
        if self._unauthorised(h):
            return True
        model = str(body.get("model", ""))
        if fl.model_404 and model not in fl.models:
            self._status(h, 404)
            h._send(404, fl.model_404.replace("{model}", model).encode())
            return True
        kind = (body.get("response_format") or {}).get("type")
        if kind and kind != "text" and kind not in fl.formats:
            status, text = fl.format_refusal
            self._status(h, status)
            h._send(status, text.replace("{type}", str(kind)).encode())
            return True
        if int(body.get("n") or 1) > 1 and fl.n_refusal is not None:
            status, text = fl.n_refusal
            self._status(h, status)
            h._send(status, text.encode())
            return True
        if body.get("logprobs") and fl.logprobs == "refuse":
            status, text = fl.logprobs_refusal
            self._status(h, status)
            h._send(status, text.encode())
            return True
        return False

    def _record(self, handler: BaseHTTPRequestHandler, body: Any) -> Recorded:
        rec = Recorded(
            handler.command,
            handler.path,
            {k.lower(): v for k, v in handler.headers.items()},
            body,
            time.perf_counter(),
            handler_id=id(handler),
        )
        with self._lock:
            self.requests.append(rec)
        return rec

    def answer(self, body: dict[str, Any]) -> tuple[str, float]:
        """The answer text and its P(anomaly) for a chat body (the oracle, or ``responder``)."""
        scene = read_scene(body)
        flags = [oracle(scene, o, self.anomaly_words) for o in scene.objects]
        p = self.p_anomaly[0] if any(flags) else self.p_anomaly[1]
        if self.responder is not None:
            return self.responder(body), p
        if (body.get("response_format") or {}).get("type") in ("json_schema", "json_object"):
            return json_text(scene, flags), p
        return paper_text(scene, flags), p

    def prefill_of(self, body: Mapping[str, Any]) -> str | None:
        """The assistant text this flavour continues, ``None`` when it starts a new turn."""
        msgs = body.get("messages") or []
        if not msgs or msgs[-1].get("role") != "assistant" or self.flavour.prefill == "new_turn":
            return None
        if self.flavour.prefill == "continue" and not body.get("continue_final_message"):
            return None
        return str(msgs[-1].get("content", ""))

    def next_token(self, prefill: str, body: Mapping[str, Any]) -> list[tuple[str, float]]:
        """Top next tokens after ``prefill``: the alphabet probe's ``k``, else the label's first token.

        Label tokens are SmolLM2's (" An" starts " Anomaly"); with ``label_in_top_k``
        false, neither label is among them.
        """
        if prefill.rstrip().endswith("i j"):
            return [(" k", -0.2), ("\n", -2.5), (" j", -3.2)]
        filler = [("\n", -2.0), (" The", -4.5), (" A", -4.7)]
        if not self.label_in_top_k:
            return [("\n", -0.3), (" The", -2.0), (" A", -2.2), (" This", -3.0)]
        scene = read_scene(body)
        flags = [oracle(scene, o, self.anomaly_words) for o in scene.objects]
        pa = self.p_anomaly[0] if any(flags) else self.p_anomaly[1]
        mass = 0.8  # the rest goes to the filler tokens
        if re.search(r'"overall"\s*:\s*"$', prefill):
            a, n = "an", "normal"
        elif scene.manipulation:
            a, n = " yes", " no"
        else:
            a, n = " An", " Normal"
        top = [(a, math.log(mass * pa + 1e-12)), (n, math.log(mass * (1 - pa) + 1e-12))]
        return sorted(top + filler, key=lambda t: -t[1])

    def completion(self, body: Mapping[str, Any]) -> dict[str, Any]:
        """A ``/v1/completions`` answer: one token after the prompt, ``logprobs: k`` alternatives."""
        prompt = str(body.get("prompt", ""))
        head, _, prefill = prompt.rpartition("<|im_start|>assistant\n")
        users = re.findall(r"<\|im_start\|>user\n(.*?)<\|im_end\|>", head, re.DOTALL)
        top = self.next_token(
            prefill, {"messages": [{"role": "user", "content": u} for u in users]}
        )
        first = max(top, key=lambda t: t[1])
        k = int(body.get("logprobs") or 0)
        logprobs = (
            {"tokens": [first[0]], "token_logprobs": [first[1]], "top_logprobs": [dict(top[:k])],
             "text_offset": [len(prompt)]}
            if k
            else None
        )  # fmt: skip
        return {
            "id": "cmpl-fake",
            "object": "text_completion",
            "model": body.get("model", MODEL),
            "choices": [
                {"text": first[0], "index": 0, "logprobs": logprobs, "finish_reason": "length"}
            ],
        }

    def _stream(self, h: Any, body: dict[str, Any], text: str, p: float, latency: float) -> None:
        """Answer ``text`` as server-sent events, one chunk per token, spread over ``latency``."""
        pieces = re.findall(r"\s*[\w'-]+|\s*[^\w\s]|\s+", text) or [text]
        lps = (
            token_logprobs(text, p)
            if body.get("logprobs") and self.flavour.logprobs == "yes"
            else None
        )
        ttft = self.ttft_s if self.ttft_s is not None else 0.1 * latency
        step = max(0.0, latency - ttft) / len(pieces)
        h.send_response(200)
        h.send_header("Content-Type", "text/event-stream")
        h.send_header("Connection", "close")
        h.end_headers()
        h.close_connection = True
        model = body.get("model", MODEL)

        def emit(obj: Any) -> None:
            h.wfile.write(
                b"data: " + (obj if isinstance(obj, bytes) else json.dumps(obj).encode()) + b"\n\n"
            )
            h.wfile.flush()

        time.sleep(ttft)
        for i, piece in enumerate(pieces):
            if self.interrupt and i > 0 and self.waiting > 0:  # llama-cpp-python: cut short
                emit(b"[DONE]")
                return
            choice: dict[str, Any] = {
                "index": 0,
                "delta": {"content": piece},
                "finish_reason": None,
            }
            if lps is not None:
                choice["logprobs"] = {"content": [lps[i]]}
            emit({"object": "chat.completion.chunk", "model": model, "choices": [choice]})
            time.sleep(step)
        emit({"object": "chat.completion.chunk", "model": model,
              "choices": [{"index": 0, "delta": {}, "finish_reason": "stop"}]})  # fmt: skip
        if (body.get("stream_options") or {}).get("include_usage"):
            usage = {
                "prompt_tokens": 100,
                "completion_tokens": len(pieces),
                "total_tokens": 100 + len(pieces),
            }
            emit({"object": "chat.completion.chunk", "model": model, "choices": [], "usage": usage})
        emit(b"[DONE]")

    def _serve_chat(self, h: Any, body: dict[str, Any]) -> None:
        prefilled = (body.get("messages") or [{}])[-1].get("role") == "assistant"
        with self._lock:  # scripted behaviours are for answers, not label-scoring requests
            b = self._script.popleft() if self._script and not prefilled else Behaviour()
        latency = self.latency_s if b.delay_s is None else b.delay_s
        streamed = bool(body.get("stream")) and not prefilled and b.kind in ("ok", "text", "hang")
        if not streamed:
            time.sleep(latency)
        if b.kind == "hang":
            time.sleep(self.hang_s)
        if b.kind in ("429", "500", "status"):
            status = {"429": 429, "500": 500}.get(b.kind, b.status)
            self._status(h, status)
            headers = {"Retry-After": b.retry_after} if b.retry_after is not None else {}
            h._send(status, {"error": {"message": f"scripted {status}"}}, headers)
            return
        if b.kind == "malformed":
            data = b'{"choices": [ {"message": '
            h.send_response(200)
            h.send_header("Content-Type", "application/json")
            h.send_header("Content-Length", str(len(data)))
            h.end_headers()
            h.wfile.write(data)
            return
        prefill = self.prefill_of(body)
        if prefill is not None and b.kind == "ok":
            top = self.next_token(prefill, body)
            first = max(top, key=lambda t: t[1])
            choice0: dict[str, Any] = {
                "index": 0,
                "message": {"role": "assistant", "content": first[0]},
                "finish_reason": "length",
                "logprobs": {
                    "content": [
                        {
                            "token": first[0],
                            "logprob": first[1],
                            "top_logprobs": [{"token": t, "logprob": v} for t, v in top],
                        }
                    ]
                },
            }
            h._send(200, {"id": "chatcmpl-prefill", "object": "chat.completion",
                          "model": body.get("model", MODEL), "choices": [choice0]})  # fmt: skip
            return
        text, p = self.answer(body)
        if b.kind == "text" and b.content is not None:
            text = b.content
        if streamed:
            self._stream(h, body, text, p, latency)
            return
        choice: dict[str, Any] = {
            "index": 0,
            "message": {"role": "assistant", "content": text},
            "finish_reason": "stop",
        }
        if body.get("logprobs") and self.flavour.logprobs == "yes":
            choice["logprobs"] = {"content": token_logprobs(text, p)}
        n = int(body.get("n") or 1) if self.flavour.n else 1
        payload = {
            "id": f"chatcmpl-{len(self.requests)}",
            "object": "chat.completion",
            "model": body.get("model", MODEL),
            "choices": [{**choice, "index": i} for i in range(n)],
            "usage": {"prompt_tokens": 100, "completion_tokens": 50, "total_tokens": 150},
        }
        if b.kind == "truncated":
            data = json.dumps(payload).encode()
            h.send_response(200)
            h.send_header("Content-Type", "application/json")
            h.send_header("Content-Length", str(len(data)))
            h.end_headers()
            h.wfile.write(data[: len(data) // 2])
            h.wfile.flush()
            h.close_connection = True
            return
        h._send(200, payload)


@pytest.fixture
def llm_server() -> Iterator[FakeLLMServer]:
    """A started :class:`FakeLLMServer` (no latency, no faults until scripted)."""
    with FakeLLMServer() as server:
        yield server


__all__ = [
    "ANOMALY_WORDS",
    "FLAVOURS",
    "Behaviour",
    "FakeLLMServer",
    "Flavour",
    "Recorded",
    "llm_server",
    "oracle",
    "read_scene",
]
