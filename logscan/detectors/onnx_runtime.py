"""The offline networks on ONNX Runtime (CPU): the same weights, more frames and texts per second.

Both shipped networks can run here: EfficientNet-Lite0 (1.4x torch's frames/s, 1.7x less
CPU, ``bench/scan.py --backbone``) and the MiniLM text encoder (1.9x, the load included,
and no transformers import). Each is
exported from its torch model once per weights file and torch/onnx version to
``~/.cache/logscan/onnx`` (written atomically; a file that does not load is exported
again; where the folder cannot be written the graph runs from memory) and run by an
ONNX Runtime session with as many threads as torch uses. Outputs equal torch's to about
1e-5 (``tests/detectors/test_onnx_runtime.py`` checks the bound), so what was computed
records the runtime it ran on.

Nothing is downloaded: the graphs are traced from the local weights.
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import threading
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from logscan._io import atomic_write_bytes
from logscan.errors import DetectorError, OutputError

log = logging.getLogger(__name__)

#: Runtimes a network can run on; ``auto`` is ONNX Runtime where it and ``onnx`` are installed.
RUNTIMES = ("auto", "torch", "onnxruntime")
#: Bumped when an exported graph changes (names, opset, dynamic axes).
EXPORT_VERSION = 1
OPSET = 17


_AVAILABLE: list[bool] = []


def onnx_available() -> bool:
    """Whether ONNX Runtime imports and the ``onnx`` package (torch's exporter needs it)
    is installed. Checked once per process; an installed but broken ONNX Runtime (a
    missing shared library) says so in one line and counts as absent, so ``auto`` runs on
    torch. ``onnx`` itself is not imported (a heavy import): only an export needs it."""
    if not _AVAILABLE:
        from importlib.util import find_spec

        ok = find_spec("onnxruntime") is not None and find_spec("onnx") is not None
        if ok:
            try:
                import onnxruntime  # noqa: F401
            except (ImportError, OSError) as err:
                log.warning("ONNX Runtime is installed but does not import (%s): using torch", err)
                ok = False
        _AVAILABLE.append(ok)
    return _AVAILABLE[0]


def resolve_runtime(runtime: str) -> str:
    """``runtime`` as the network will run: ``auto`` becomes ``onnxruntime`` where it is
    installed, else ``torch``; an unknown name or a missing ONNX Runtime is an error."""
    if runtime not in RUNTIMES:
        raise DetectorError(f"unknown runtime {runtime!r}; use one of {list(RUNTIMES)}")
    if runtime == "auto":
        return "onnxruntime" if onnx_available() else "torch"
    if runtime == "onnxruntime" and not onnx_available():
        raise DetectorError(
            "runtime 'onnxruntime' needs the 'onnxruntime' and 'onnx' packages "
            "(pip install onnxruntime onnx), or set runtime = 'torch'"
        )
    return runtime


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "logscan" / "onnx"


def export_path(name: str, *identity: object) -> Path:
    """Where the graph ``name`` (one network, size and weights) is kept: the versions of
    torch, onnx and this exporter are in its key, so an upgrade exports again instead of
    reusing it, and the export then removes the graphs of ``name`` the older versions wrote."""
    from importlib.metadata import version

    import torch

    key = repr((identity, torch.__version__, version("onnx"), EXPORT_VERSION))
    return cache_dir() / f"{name}-{hashlib.sha256(key.encode()).hexdigest()[:16]}.onnx"


def _prune(path: Path) -> None:
    """Remove the other versions' graphs of the same name as ``path`` (``<name>-<key>.onnx``)."""
    name = path.stem.rsplit("-", 1)[0]
    for old in path.parent.glob(f"{name}-*.onnx"):
        if old != path and old.stem.rsplit("-", 1)[0] == name:
            try:
                old.unlink()
                log.info("%s: removed (a graph of an older torch, onnx or logscan)", old)
            except OSError:
                pass  # another process's, or read-only: harmless


def content_tag(path: Path) -> str:
    """A cheap fingerprint of a weights file: its size and its first and last MiB (the same
    file in another virtual environment has the same tag; a changed one, a new tag)."""
    size = path.stat().st_size
    h = hashlib.sha256(str(size).encode())
    with open(path, "rb") as fh:
        h.update(fh.read(1 << 20))
        fh.seek(max(0, size - (1 << 20)))
        h.update(fh.read(1 << 20))
    return h.hexdigest()[:16]


def _trace(module: Any, args: tuple[Any, ...], inputs: list[str], outputs: list[str],
           dynamic: dict[str, dict[int, str]]) -> bytes:  # fmt: skip
    """``module`` traced with ``args`` by torch's TorchScript exporter, as ONNX bytes."""
    import torch

    buf = io.BytesIO()
    with warnings.catch_warnings():
        # The exporter warns about its own deprecation and about Python arithmetic on
        # shapes it traces (Lite0's "same" padding), which is static for one image size.
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module.eval(),
            args,
            buf,  # type: ignore[arg-type]  # the TorchScript exporter takes file objects too
            input_names=inputs,
            output_names=outputs,
            dynamic_axes=dynamic,
            opset_version=OPSET,
            dynamo=False,
        )
    return buf.getvalue()


class OnnxSession:
    """An ONNX Runtime session of the graph at ``path``, exported by ``export`` where the
    file is missing or does not load. Thread-safe (ONNX Runtime sessions are)."""

    def __init__(self, path: Path, export: Callable[[], bytes], threads: int) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = max(1, threads)
        opts.inter_op_num_threads = 1
        # No busy-waiting between ops: on a shared few-core machine the spinning threads
        # take the cores the frame decode and the other stages need.
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        opts.log_severity_level = 3
        self.path = path
        self.session: Any = None

        def load(source: str | bytes) -> Any:
            return ort.InferenceSession(source, opts, providers=["CPUExecutionProvider"])

        if path.exists():
            try:
                self.session = load(str(path))
            except Exception as err:  # ONNX Runtime's errors share no base: truncated, foreign
                log.info("%s: cannot load (%s); exporting it again", path, err)
        if self.session is not None:
            return
        try:
            data = export()
        except Exception as err:
            raise DetectorError(f"cannot export {path.name} to ONNX: {err}") from err
        source: str | bytes = data
        try:
            atomic_write_bytes(path, data)
            source = str(path)
            _prune(path)
        except OutputError as err:  # a read-only cache: run from memory
            log.info("%s: cannot cache the exported graph (%s); running it from memory", path, err)
        try:
            self.session = load(source)
        except Exception as err:
            raise DetectorError(f"ONNX Runtime cannot load {path.name}: {err}") from err

    def run(self, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        return list(self.session.run(None, feeds))


_SESSIONS: dict[tuple[Path, int], OnnxSession] = {}
_LOCK = threading.Lock()


def session(path: Path, export: Callable[[], bytes], threads: int) -> OnnxSession:
    """One session per graph file and thread count per process."""
    key = (path, threads)
    with _LOCK:
        if key not in _SESSIONS:
            _SESSIONS[key] = OnnxSession(path, export, threads)
        return _SESSIONS[key]


class BackboneSession:
    """EfficientNet-Lite0 on ONNX Runtime: float32 ``(N, 3, S, S)`` -> ``(pooled, logits)``."""

    def __init__(
        self, module: Callable[[], Any], weights_sha256: str, image_size: int, threads: int
    ) -> None:
        def export() -> bytes:
            import torch

            x = torch.zeros(1, 3, image_size, image_size)
            axes = {"x": {0: "n"}, "pooled": {0: "n"}, "logits": {0: "n"}}
            return _trace(module(), (x,), ["x"], ["pooled", "logits"], axes)

        name = f"efficientnet-lite0-{image_size}-{weights_sha256[:8]}"
        path = export_path(name, weights_sha256, image_size)
        self.session = session(path, export, threads)

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pooled, logits = self.session.run({"x": np.ascontiguousarray(x, np.float32)})
        return pooled, logits


class TextSession:
    """A BERT-style sentence encoder on ONNX Runtime, tokenised by ``tokenizers`` (no
    transformers import once the graph is exported): text -> mean-pooled unit vector."""

    #: transformers' BERT tokenizer truncates at the model's 512 positions, without padding
    #: (the tokenizer.json of all-MiniLM-L6-v2 says 128 and pads to 128: not used).
    MAX_LENGTH = 512

    def __init__(self, model_path: Path, threads: int) -> None:
        from tokenizers import Tokenizer

        weights = model_path / "model.safetensors"
        try:
            tag = content_tag(weights)
            self.tokenizer = Tokenizer.from_file(str(model_path / "tokenizer.json"))
        except Exception as err:  # tokenizers raises plain Exceptions
            raise DetectorError(
                f"{str(model_path)!r}: cannot load the text encoder: {err}"
            ) from err
        self.tokenizer.no_padding()
        self.tokenizer.enable_truncation(max_length=self.MAX_LENGTH)

        def export() -> bytes:
            import torch
            from transformers import AutoModel

            model = AutoModel.from_pretrained(model_path, local_files_only=True).eval()
            ids = torch.ones(1, 8, dtype=torch.int64)
            axes = {
                k: {0: "n", 1: "len"} for k in ("input_ids", "attention_mask", "token_type_ids")
            }
            axes["hidden"] = {0: "n", 1: "len"}

            class Hidden(torch.nn.Module):
                def __init__(self) -> None:
                    super().__init__()
                    self.model = model

                def forward(self, a: Any, b: Any, c: Any) -> Any:
                    return self.model(input_ids=a, attention_mask=b, token_type_ids=c)[0]

            return _trace(
                Hidden(), (ids, ids, torch.zeros_like(ids)),
                ["input_ids", "attention_mask", "token_type_ids"], ["hidden"], axes,
            )  # fmt: skip

        self.session = session(export_path(f"minilm-{tag[:8]}", tag), export, threads)

    def encode_one(self, text: str) -> np.ndarray:
        enc = self.tokenizer.encode(text)
        feeds = {
            "input_ids": np.asarray([enc.ids], np.int64),
            "attention_mask": np.asarray([enc.attention_mask], np.int64),
            "token_type_ids": np.asarray([enc.type_ids], np.int64),
        }
        (hidden,) = self.session.run(feeds)
        pooled = hidden[0].mean(axis=0, dtype=np.float32)  # one text: every token is real
        return (pooled / max(float(np.linalg.norm(pooled)), 1e-12)).astype(np.float32)


__all__ = [
    "RUNTIMES",
    "BackboneSession",
    "OnnxSession",
    "TextSession",
    "export_path",
    "onnx_available",
    "resolve_runtime",
]
