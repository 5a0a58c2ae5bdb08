"""The ``llamacpp`` backend: a GGUF model in-process through ``llama-cpp-python``.

Optional (``pip install 'logscan[llamacpp]'``; llama-cpp-python builds from
source). The default embedded backend is ``local`` (transformers, no build);
use this one for larger quantized GGUF models. In ``score`` mode (the default)
the model is not asked to write the chain of thought: the prompt ends with the
overall-label line and the backend compares the log-probabilities of the
anomaly and normal label words. ``generate`` mode writes a full answer
(JSON-grammar constrained when a schema is asked for). The ``Llama`` object
stays loaded and llama.cpp keeps the KV state of the shared prompt prefix, so
only the description is evaluated per query.
"""

from __future__ import annotations

import json
import math
import os
import threading
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from logscan.errors import LLMError
from logscan.llm.base import LLMRequest, LLMResponse
from logscan.llm.local import (
    EmbeddedBackend,
    chat_prompt,
    common_prefix,
    label_probability,
)
from logscan.llm.options import LlamaCppOptions

_BUILD_LOCK = threading.Lock()


class LlamaCppBackend(EmbeddedBackend):
    """A GGUF model run in-process by llama.cpp (``pip install 'logscan[llamacpp]'``)."""

    engine: ClassVar[str] = "llama.cpp"
    name: ClassVar[str] = "llamacpp"
    Options: ClassVar[type[LlamaCppOptions]] = LlamaCppOptions
    requires: ClassVar[tuple[tuple[str, str], ...]] = (
        ("llama_cpp", "pip install 'logscan[llamacpp]' (builds llama-cpp-python from source)"),
    )

    def __init__(
        self,
        model_path: str | Path | None = None,
        n_ctx: int = 4096,
        n_threads: int | None = None,
        mode: str = "score",
        seed: int = 0,
        extra_bufts: bool = False,
        label_threshold: float = 0.5,
    ) -> None:
        self._configure(
            model_path, n_ctx=n_ctx, mode=mode, seed=seed, label_threshold=label_threshold
        )
        self.n_threads = n_threads or max(1, min(8, len(os.sched_getaffinity(0))))
        #: Generate mode constrains answers to the verdict JSON schema with a llama.cpp grammar.
        self.structured = mode == "generate"
        # llama.cpp's weight-repacking buffers (AMX) segfault on this machine class; off by default.
        self.extra_bufts = extra_bufts
        self._llm: Any = None
        self._lock = threading.Lock()
        #: Prompt tokens evaluated vs. taken from llama.cpp's KV state (the warm prefix).
        self.evaluated_tokens = 0
        self.reused_tokens = 0

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_llm"] = None
        state["_lock"] = None
        return state

    def load(self) -> Any:
        """Load the model once (it stays warm for the backend's lifetime)."""
        if self._llm is not None:
            return self._llm
        path = self._resolve()
        try:
            import llama_cpp
        except ImportError as err:
            raise LLMError(
                "llamacpp backend needs llama-cpp-python: pip install 'logscan[llamacpp]' "
                "(it builds from source; the default embedded backend 'local' needs no build)"
            ) from err
        with _BUILD_LOCK:
            low = llama_cpp.llama_cpp
            original = low.llama_model_default_params

            def params() -> Any:
                p = original()
                if hasattr(p, "use_extra_bufts"):
                    p.use_extra_bufts = self.extra_bufts
                return p

            low.llama_model_default_params = params
            try:
                self._llm = llama_cpp.Llama(
                    model_path=str(path),
                    n_ctx=self.n_ctx,
                    n_threads=self.n_threads,
                    seed=self.seed,
                    verbose=False,
                )
            except (ValueError, RuntimeError) as err:
                raise LLMError(f"{str(path)!r}: cannot load GGUF model: {err}") from err
            finally:
                low.llama_model_default_params = original
        return self._llm

    def _complete_sync(self, request: LLMRequest) -> LLMResponse:
        with self._lock:
            llm = self.load()
            template = str(llm.metadata.get("tokenizer.chat_template", ""))
            try:
                if self.mode == "score":
                    return self._score(llm, template, request)
                return self._generate(llm, template, request)
            except (ValueError, RuntimeError) as err:
                raise LLMError(
                    f"{str(self.model_path)!r}: llama.cpp inference failed: {err}"
                ) from err

    # -- label scoring ------------------------------------------------------
    def _eval_suffix(self, llm: Any, tokens: list[int]) -> np.ndarray:
        """Evaluate ``tokens`` reusing the cached common prefix; log-softmax of the last logits."""
        if len(tokens) >= self.n_ctx:
            raise LLMError(
                f"llamacpp backend: prompt of {len(tokens)} tokens exceeds n_ctx={self.n_ctx}"
            )
        k = common_prefix(list(llm.input_ids[: llm.n_tokens]), tokens[:-1])
        llm.n_tokens = k
        llm.eval(tokens[k:])
        self.evaluated_tokens += len(tokens) - k
        self.reused_tokens += k
        logits = np.ctypeslib.as_array(llm._ctx.get_logits(), shape=(llm.n_vocab(),)).astype(
            np.float64
        )
        logits -= logits.max()
        return np.asarray(logits - math.log(float(np.exp(logits).sum())))

    def _sequence_logprob(self, llm: Any, prefix: list[int], first: np.ndarray, word: str) -> float:
        ids = llm.tokenize(word.encode(), add_bos=False, special=False)
        total = float(first[ids[0]])
        for i in range(1, len(ids)):
            total += float(self._eval_suffix(llm, prefix + ids[:i])[ids[i]])
        return total

    def _score(self, llm: Any, template: str, req: LLMRequest) -> LLMResponse:
        prefix = req.score_prefix or "Overall Scenario Classification:"
        prompt = chat_prompt(req.messages, template, prefix)
        tokens = llm.tokenize(prompt.encode(), add_bos=False, special=True)
        first = self._eval_suffix(llm, tokens)
        anomaly, normal = req.labels
        la = self._sequence_logprob(llm, tokens, first, " " + anomaly)
        ln = self._sequence_logprob(llm, tokens, first, " " + normal)
        p = label_probability(la, ln)
        label = anomaly if p >= self.label_threshold else normal
        return LLMResponse(text=f"{prefix} {label}.", p_anomaly=p, model=self.model)

    # -- free generation ----------------------------------------------------
    def _generate(self, llm: Any, template: str, req: LLMRequest) -> LLMResponse:
        kwargs: dict[str, Any] = {}
        if req.json_schema is not None:
            from llama_cpp import LlamaGrammar

            kwargs["grammar"] = LlamaGrammar.from_json_schema(
                json.dumps(req.json_schema), verbose=False
            )
        prompt = chat_prompt(req.messages, template)
        out = llm.create_completion(
            prompt,
            max_tokens=req.max_tokens,
            temperature=req.temperature,
            seed=req.seed if req.seed is not None else self.seed,
            stop=["<|im_end|>"],
            **kwargs,
        )
        text = str(out["choices"][0]["text"])
        return LLMResponse(text=text, model=self.model, structured=req.json_schema is not None)


__all__ = ["LlamaCppBackend"]
