"""The ``owlvit`` describer: an open-vocabulary detector over objects x predicates.

Loads OWL-ViT or OWLv2 through ``transformers`` from a local weights directory
(nothing is downloaded), queries every ``"<object> <predicate>"`` phrase of the
vocabulary, and turns the boxes above a threshold into a scene description,
as the paper does for its driving experiments.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from logscan.cache import make_key
from logscan.describe.base import DescribeContext, check_lengths, model_links
from logscan.describe.options import OwlViTOptions
from logscan.errors import ConfigError, DescribeError
from logscan.records import Frame, LogInfo, PerceptionLink, SceneDescription, SceneObject
from logscan.registry import check_required

if TYPE_CHECKING:
    from logscan.sections import DescribeConfig

_VOCAB_FILE = Path(__file__).with_name("vocabulary.toml")


@cache
def default_vocabulary() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The shipped objects and predicates (``describe/vocabulary.toml``)."""
    data = tomllib.loads(_VOCAB_FILE.read_text())
    return tuple(data["objects"]), tuple(data["predicates"])


def build_vocabulary(
    objects: Sequence[str], predicates: Sequence[str], *, bare: bool = True
) -> list[tuple[str, str]]:
    """Every ``(object, predicate)`` pair, plus ``(object, "")`` when ``bare``; order kept, no repeats."""
    pairs: list[tuple[str, str]] = []
    seen = set()
    for obj in objects:
        obj = " ".join(obj.split())
        if not obj:
            continue
        for pred in ([""] if bare else []) + [" ".join(p.split()) for p in predicates]:
            if (obj, pred) not in seen:
                seen.add((obj, pred))
                pairs.append((obj, pred))
    if not pairs:
        raise DescribeError("owlvit: the vocabulary is empty (options 'objects' / 'predicates')")
    return pairs


def query_texts(vocabulary: Sequence[tuple[str, str]]) -> list[str]:
    """The detector's text queries, one per vocabulary entry."""
    return [f"a photo of a {o} {p}".strip() for o, p in vocabulary]


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x0 = np.maximum(a[0], b[:, 0])
    y0 = np.maximum(a[1], b[:, 1])
    x1 = np.minimum(a[2], b[:, 2])
    y1 = np.minimum(a[3], b[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)

    def area(z: np.ndarray) -> np.ndarray:
        return np.clip(z[..., 2] - z[..., 0], 0, None) * np.clip(z[..., 3] - z[..., 1], 0, None)

    return np.asarray(inter / np.maximum(area(a) + area(b) - inter, 1e-9))


def detections_to_description(
    boxes: np.ndarray,
    scores: np.ndarray,
    labels: np.ndarray,
    vocabulary: Sequence[tuple[str, str]],
    *,
    threshold: float = 0.1,
    iou: float = 0.5,
    max_objects: int = 12,
    t_ns: int | None = None,
    source: str = "owlvit",
) -> SceneDescription:
    """Boxes (N,4 px xyxy), scores (N,), vocabulary indices (N,) -> a description.

    Keeps scores >= ``threshold``, suppresses boxes overlapping a stronger one by
    more than ``iou`` (one phrase per object), drops repeated phrases, and orders
    objects by descending score.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    if not (len(boxes) == len(scores) == len(labels)):
        raise DescribeError(
            f"owlvit: {len(boxes)} boxes, {len(scores)} scores, {len(labels)} labels differ"
        )
    order = [i for i in np.argsort(-scores, kind="stable") if scores[i] >= threshold]
    kept: list[int] = []
    for i in order:
        if kept and np.any(_iou(boxes[i], boxes[kept]) > iou):
            continue
        kept.append(int(i))
    objects = []
    phrases = set()
    for i in kept:
        if not 0 <= labels[i] < len(vocabulary):
            raise DescribeError(f"owlvit: label index {int(labels[i])} outside the vocabulary")
        obj, pred = vocabulary[labels[i]]
        if (obj, pred) in phrases:
            continue
        phrases.add((obj, pred))
        b = boxes[i]
        objects.append(
            SceneObject(
                obj, pred, (float(b[0]), float(b[1]), float(b[2]), float(b[3])), float(scores[i])
            )
        )
        if len(objects) >= max_objects:
            break
    # the model looked at the frame: no box above threshold is an observed empty scene
    return SceneDescription(
        tuple(objects), source, {}, t_ns, state="described" if objects else "empty"
    )


class OwlViTDescriber:
    """Open-vocabulary detection describer (OWL-ViT / OWLv2 from a local directory)."""

    name: ClassVar[str] = "owlvit"
    #: Detection is costly: the scan caches its descriptions by frame digest.
    expensive: ClassVar[bool] = True
    needs_images: ClassVar[bool] = True
    Options: ClassVar[type[OwlViTOptions]] = OwlViTOptions

    @classmethod
    def from_config(cls, section: DescribeConfig) -> OwlViTDescriber:
        """The describer ``[describe.owlvit]`` describes; the weights must be a local model folder."""
        opts: OwlViTOptions = section.plugin_options(cls.name)
        check_required(opts, f"describer {cls.name!r}", f"[describe.{cls.name}]")
        if not (Path(opts.weights) / "config.json").is_file():
            raise ConfigError(
                f"[describe.owlvit] weights {opts.weights!r}: no config.json there; it must be a "
                "local OWL-ViT/OWLv2 model directory (nothing is downloaded)"
            )
        return cls(
            weights=opts.weights,
            objects=opts.objects or None,
            predicates=opts.predicates or None,
            threshold=opts.threshold,
            batch_size=opts.batch_size,
            max_objects=opts.max_objects,
            device=opts.device,
        )

    def __init__(
        self,
        weights: str | Path | None = None,
        objects: Sequence[str] | None = None,
        predicates: Sequence[str] | None = None,
        threshold: float = 0.1,
        batch_size: int = 4,
        max_objects: int = 12,
        device: str = "cpu",
    ) -> None:
        d_obj, d_pred = default_vocabulary()
        self.weights = Path(weights) if weights is not None else None
        self.vocabulary = build_vocabulary(objects or d_obj, predicates or d_pred)
        self.threshold = threshold
        self.batch_size = max(1, int(batch_size))
        self.max_objects = max_objects
        self.device = device
        self._model: Any = None
        self._processor: Any = None
        self._text_inputs: Any = None
        self._kind = ""

    @property
    def fingerprint(self) -> str:
        """What the descriptions depend on: weights, vocabulary, threshold (a cache key part)."""
        return make_key(
            self.name, str(self.weights), self.vocabulary, self.threshold, self.max_objects
        )

    def _load(self) -> None:
        if self._model is not None:
            return
        if self.weights is None:
            raise DescribeError(
                "owlvit describer needs option 'weights': a local OWL-ViT/OWLv2 directory "
                "(config.json + weights); nothing is downloaded"
            )
        if not (self.weights / "config.json").is_file():
            raise DescribeError(
                f"{str(self.weights)!r}: no config.json; option 'weights' must be a local "
                "OWL-ViT/OWLv2 model directory"
            )
        try:
            import torch  # noqa: F401
            from transformers import AutoConfig, AutoProcessor

            cfg = AutoConfig.from_pretrained(self.weights, local_files_only=True)
            self._kind = str(cfg.model_type)
            if self._kind == "owlv2":
                from transformers import Owlv2ForObjectDetection as Model
            elif self._kind == "owlvit":
                from transformers import OwlViTForObjectDetection as Model  # type: ignore[assignment]
            else:
                raise DescribeError(
                    f"{str(self.weights)!r}: model type {self._kind!r} is not OWL-ViT or OWLv2"
                )
            self._processor = AutoProcessor.from_pretrained(self.weights, local_files_only=True)
            model = Model.from_pretrained(self.weights, local_files_only=True)
            self._model = model.to(self.device).eval()  # type: ignore[arg-type]
        except DescribeError:
            raise
        except Exception as err:
            raise DescribeError(
                f"{str(self.weights)!r}: cannot load OWL-ViT weights: {err}"
            ) from err

    def needed_topics(self, info: LogInfo) -> list[str]:
        """Pixels only: no topic besides the cameras."""
        return []

    def links(self, context: DescribeContext) -> tuple[PerceptionLink, ...]:
        """Every camera is described from its pixels by this model."""
        return model_links(context.info, self.name)

    def describe(self, frames: Sequence[Frame], context: DescribeContext) -> list[SceneDescription]:
        """Detect the vocabulary in each frame, ``batch_size`` frames per forward pass."""
        if not frames:
            return []
        self._load()
        import torch

        queries = query_texts(self.vocabulary)
        out: list[SceneDescription] = []
        for start in range(0, len(frames), self.batch_size):
            batch = frames[start : start + self.batch_size]
            inputs = self._processor(
                text=[queries] * len(batch), images=[f.image for f in batch], return_tensors="pt"
            ).to(self.device)
            with torch.inference_mode():
                res = self._model(**inputs)
            logits = res.logits.sigmoid().cpu().numpy()  # (B, patches, queries)
            pred = res.pred_boxes.cpu().numpy()  # (B, patches, 4) cx, cy, w, h normalised
            for k, frame in enumerate(batch):
                h, w = frame.height, frame.width
                sx, sy = (max(h, w), max(h, w)) if self._kind == "owlv2" else (w, h)
                cx, cy, bw, bh = (pred[k][:, j] for j in range(4))
                boxes = np.stack(
                    [
                        (cx - bw / 2) * sx,
                        (cy - bh / 2) * sy,
                        (cx + bw / 2) * sx,
                        (cy + bh / 2) * sy,
                    ],
                    axis=1,
                )
                boxes = np.clip(boxes, 0, [w, h, w, h])
                labels = logits[k].argmax(axis=1)
                scores = logits[k].max(axis=1)
                out.append(
                    detections_to_description(
                        boxes,
                        scores,
                        labels,
                        self.vocabulary,
                        threshold=self.threshold,
                        max_objects=self.max_objects,
                        t_ns=frame.t_ns,
                        source=self.name,
                    )
                )
        check_lengths(self.name, frames, out)
        return out


__all__ = [
    "OwlViTDescriber",
    "build_vocabulary",
    "default_vocabulary",
    "detections_to_description",
    "query_texts",
]
