"""Fitted detector bundles: collect nominal data, fit, store by fingerprint, load.

``logscan fit NOMINAL --out MODELS`` writes one bundle per profile;
``logscan scan --models MODELS`` loads them, and ``--nominal DIR`` (or a
``nominal/`` folder inside the scanned tree) fits on the fly. Bundles fitted on
the fly are stored under the cache folder by the fingerprint of the nominal
data and the detector settings, so an unchanged nominal set is fitted once.
"""

from __future__ import annotations

import hashlib
import logging
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan import __version__
from logscan.cache import Cache
from logscan.config import DetectConfig, ScanConfig
from logscan.errors import DetectorError, LogscanError
from logscan.records import Frame, LogInfo, SceneDescription
from logscan.versions import detector_versions

if TYPE_CHECKING:  # numpy is imported by what handles images, not to plan a scan
    import numpy as np

log = logging.getLogger("logscan")

#: Frames wider than this are downscaled before any image detector sees them
#: (at fit and at score time alike), which bounds memory for HD cameras.
MAX_DETECTOR_WIDTH = 640


def profile_of(info: LogInfo) -> str:
    """``manipulation`` when the log carries a task instruction, else ``driving``."""
    return "manipulation" if info.topics_with_role("task") else "driving"


def prepare_image(image: np.ndarray) -> np.ndarray:
    h, w = image.shape[:2]
    if w <= MAX_DETECTOR_WIDTH:
        return image
    import cv2  # here: a rescan that reuses every log never loads OpenCV

    scale = MAX_DETECTOR_WIDTH / w
    return cv2.resize(
        image, (MAX_DETECTOR_WIDTH, max(1, round(h * scale))), interpolation=cv2.INTER_AREA
    )


#: Fewer observed nominal descriptions than this and the text detectors are not fitted.
MIN_NOMINAL_DESCRIPTIONS = 4


@dataclass
class NominalSamples:
    """Nominal frames gathered camera by camera: every image, the *observed* descriptions,
    the calibration group of each, and a digest of what was taken.

    A frame the describer could not see (``unmatched`` / ``no_source``) adds its image
    but no description: the text detectors must not learn "nothing there" as the
    nominal scene. Used for a nominal folder (:func:`collect_nominal`) and for the
    intervals reviewers accepted (:func:`logscan.review.accepted_nominal`) alike.
    """

    #: The running digest (a ``hashlib`` object): frame digests, and of each observed
    #: description what the text detectors read of it (its text, and the motion the
    #: relations stage gave each object: ``detector_digest``), so a bundle fitted on
    #: other motion verdicts is not reused.
    digest: Any
    #: Whether each frame's description state is digested too (a nominal folder's
    #: fingerprint has it, the accepted intervals' has not: both stay as they were).
    digest_states: bool = True
    images: list[np.ndarray] = field(default_factory=list)
    descriptions: list[SceneDescription] = field(default_factory=list)
    groups: list[str] = field(default_factory=list)
    description_groups: list[str] = field(default_factory=list)

    def add(
        self, frames: Sequence[Frame], descriptions: Sequence[SceneDescription], group: str
    ) -> None:
        """Frames of one camera with their descriptions, all in calibration group ``group``."""
        for f, desc in zip(frames, descriptions, strict=True):
            self.images.append(prepare_image(f.image))
            self.groups.append(group)
            self.digest.update(f.digest.encode())
            if self.digest_states:
                self.digest.update(desc.state.encode())
            if desc.observed:
                self.descriptions.append(desc)
                self.description_groups.append(group)
                self.digest.update(desc.detector_digest().encode())


@dataclass
class NominalData:
    """Nominal frames of one profile: every sampled image, and the *observed* descriptions.

    A frame the describer could not see (``unmatched`` / ``no_source``) adds its
    image but no description: the text detectors must not learn "nothing there"
    as the nominal scene. ``frames`` counts all sampled frames.
    """

    profile: str
    images: list[np.ndarray]
    descriptions: list[SceneDescription]
    #: The log each frame came from: calibration holds out whole logs, so the
    #: 95 % threshold is measured on nominal data the detector has not seen.
    groups: list[str]
    logs: list[str]
    fingerprint: str
    #: The log of each observed description (``groups`` is per image).
    description_groups: list[str] = field(default_factory=list)
    corrupt_frames: int = 0


def _group(path: Path, camera: str, by: str) -> str:
    """The calibration group of a nominal frame (``[detect] calibration_groups``)."""
    return {"log": str(path), "camera": f"{path}#{camera}", "none": ""}[by]


def collect_nominal(cfg: ScanConfig, nominal_dir: Path, profile: str) -> NominalData:
    """Sample and describe every log of ``profile`` under ``nominal_dir``."""
    from logscan.describe import context_for, describer_from_config
    from logscan.logs import SamplingPolicy, find_logs, open_log
    from logscan.logs.sampling import SampleStats

    d = cfg.describe
    d_cfg = cfg.detect
    describer = describer_from_config(cfg.describe)
    h = hashlib.sha256()
    samples = NominalSamples(h)
    used: list[str] = []
    corrupt = 0
    for path in find_logs(nominal_dir):
        try:
            with open_log(path) as lg:
                info = lg.info
                if profile_of(info) != profile:
                    continue
                context = context_for(lg, describer, info)
                for cam in info.topics_with_role("camera"):
                    if cfg.cameras and cam.name not in cfg.cameras:
                        continue
                    stats = SampleStats()
                    frames = list(SamplingPolicy.of(cfg).frames(lg, cam.name, stats=stats))
                    if stats.corrupt:
                        corrupt += len(stats.corrupt)
                        log.warning(
                            "nominal log %s: %d undecodable frame(s) on %s skipped (first: %s)",
                            path,
                            len(stats.corrupt),
                            cam.name,
                            stats.corrupt[0][1],
                        )
                    if not frames:
                        continue
                    descs = describer.describe(frames, context)
                    samples.add(frames, descs, _group(path, cam.name, d_cfg.calibration_groups))
        except LogscanError as err:
            log.warning("nominal log %s skipped: %s", path, err)
            continue
        used.append(str(path))
    h.update(
        repr(
            (profile, cfg.detectors_for(profile), cfg.seed, cfg.rate_hz, d.describer, __version__)
        ).encode()
    )
    versions = detector_versions(cfg.detectors_for(profile))
    if versions:  # only detectors whose scores changed since (the others keep their fingerprints)
        h.update(repr(versions).encode())
    if cfg.detect != DetectConfig():  # default settings keep the fingerprints of before [detect]
        h.update(repr(cfg.detect.__dict__).encode())
    return NominalData(
        profile,
        samples.images,
        samples.descriptions,
        samples.groups,
        used,
        h.hexdigest(),
        samples.description_groups,
        corrupt,
    )


class ModelStore:
    """Per-profile detector bundles for one scan, built on first use."""

    def __init__(
        self, cfg: ScanConfig, cache: Cache, *, preloaded: Mapping[str, Any] | None = None
    ) -> None:
        """``preloaded``: bundles already fitted by profile (shipped to a Ray worker)."""
        self.cfg = cfg
        self.cache = cache
        self._bundles: dict[str, Any] = dict(preloaded or {})
        self._nominal: Path | None = None
        #: One-line notes for the scan summary (e.g. text detectors skipped).
        self.notes: list[str] = []

    def nominal_dir(self, root: Path) -> Path | None:
        """The nominal set, which is never scanned itself: ``--nominal`` if given,
        else a ``nominal/`` folder inside ``root``. Detectors are fitted on it unless
        ``--models`` gives fitted bundles."""
        if self.cfg.nominal:
            self._nominal = Path(self.cfg.nominal)
        elif root.is_dir() and (root / "nominal").is_dir():
            self._nominal = root / "nominal"
        return self._nominal

    def loaded(self) -> dict[str, Any]:
        return dict(self._bundles)

    def bundle(self, profile: str) -> Any | None:
        if profile not in self._bundles:
            self._bundles[profile] = self._get(profile)
        return self._bundles[profile]

    def _get(self, profile: str) -> Any | None:
        from logscan.detectors import DetectorBundle

        if self.cfg.models:
            path = Path(self.cfg.models) / profile
            if not path.is_dir():
                log.warning(
                    "no %s bundle in %s: detectors skipped for %s logs",
                    profile,
                    self.cfg.models,
                    profile,
                )
                return None
            return DetectorBundle.load(path)
        if self._nominal is None:
            return None
        data = collect_nominal(self.cfg, self._nominal, profile)
        if not data.images:
            log.warning("no nominal %s logs under %s: detectors skipped", profile, self._nominal)
            return None
        names, note = fitted_names(self.cfg, data)
        if note:
            self.notes.append(note)
        if not names:
            self.notes.append(
                f"no {profile} detector can be fitted on {self._nominal}: detectors skipped"
            )
            return None
        store = Path(self.cfg.cache).parent / "models" / f"{profile}-{data.fingerprint[:20]}"
        if store.is_dir():
            try:
                return DetectorBundle.load(store)
            except (DetectorError, OSError) as err:
                log.warning("cached bundle %s unusable (%s): refitting", store, err)
        bundle = fit_profile(self.cfg, data, names)
        save_bundle_atomic(bundle, store)
        return bundle

    def describe_models(self) -> list[str]:
        kinds = set()
        for bundle in self._bundles.values():
            if bundle is None:
                continue
            for det in bundle.detectors.values():
                kinds.add(det.kind)
        out = []
        if "image" in kinds:
            out.append("EfficientNet-Lite0 (ImageNet) backbone for image detectors")
        if "text" in kinds:
            out.append("all-MiniLM-L6-v2 sentence embeddings for text detectors")
        return out


def fitted_names(cfg: ScanConfig, data: NominalData) -> tuple[list[str], str | None]:
    """The profile's detectors that the nominal data can fit, and a note on those it cannot.

    Text detectors need observed descriptions: a camera-only nominal set (no
    perception) fits the image detectors alone, with one note saying so.
    """
    from logscan.detectors.registry import get_detector

    names = list(cfg.detectors_for(data.profile))
    if len(data.descriptions) >= MIN_NOMINAL_DESCRIPTIONS:
        return names, None
    text = [n for n in names if getattr(get_detector(n), "kind", "image") == "text"]
    if not text:
        return names, None
    note = (
        f"nominal {data.profile} logs ({len(data.logs)}) have {len(data.descriptions)} described "
        f"frames of {len(data.images)} (no perception to describe them): text detectors "
        f"{', '.join(text)} not fitted; image detectors fitted on the images alone"
    )
    log.warning(note)
    return [n for n in names if n not in text], note


def fit_profile(cfg: ScanConfig, data: NominalData, names: Sequence[str] | None = None) -> Any:
    from logscan.detectors import fit_bundle

    if names is None:
        names = fitted_names(cfg, data)[0]
    if not names:
        raise LogscanError(f"no detector can be fitted on the nominal {data.profile} logs")
    log.info(
        "fitting %s on %d nominal frames of %s", ", ".join(names), len(data.images), data.profile
    )
    import numpy as np

    return fit_bundle(
        names,
        images=np.stack(data.images) if _same_shape(data.images) else data.images,
        descriptions=data.descriptions,
        groups=data.description_groups or None,
        image_groups=data.groups,
        seed=cfg.seed,
        fingerprint=data.fingerprint,
        quantile=cfg.detect.quantile,
        calibration_fraction=cfg.detect.calibration_fraction,
        config=cfg.detect.detectors,
    )


def _same_shape(images: Sequence[np.ndarray]) -> bool:
    return len({im.shape for im in images}) == 1


def save_bundle_atomic(bundle: Any, dest: Path) -> None:
    """Save into a temp folder beside ``dest`` and rename: never a half-written bundle."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=dest.parent))
    try:
        bundle.save(tmp)
        if dest.exists():
            shutil.rmtree(dest)
        tmp.rename(dest)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def fit_models(
    cfg: ScanConfig,
    nominal_dir: Path,
    out: Path,
    notes: list[str] | None = None,
    extend: Callable[[str, NominalData], NominalData] | None = None,
) -> dict[str, Path]:
    """``logscan fit``: fit one bundle per profile found under ``nominal_dir``.

    ``notes`` (if given) receives one line per profile whose text detectors were
    skipped (a camera-only nominal set). ``extend`` (if given) may add to a profile's
    nominal data before it is fitted (``logscan fit --accepted``).
    """
    written: dict[str, Path] = {}
    for profile in cfg.profiles:
        data = collect_nominal(cfg, nominal_dir, profile)
        if extend is not None:
            data = extend(profile, data)
        if not data.images:
            continue
        names, note = fitted_names(cfg, data)
        if note and notes is not None:
            notes.append(note)
        if not names:
            continue
        bundle = fit_profile(cfg, data, names)
        save_bundle_atomic(bundle, out / profile)
        written[profile] = out / profile
    if not written:
        raise LogscanError(f"{str(nominal_dir)!r}: no nominal logs with a camera found")
    return written


__all__ = [
    "MAX_DETECTOR_WIDTH",
    "MIN_NOMINAL_DESCRIPTIONS",
    "ModelStore",
    "NominalData",
    "NominalSamples",
    "collect_nominal",
    "fit_models",
    "fitted_names",
    "prepare_image",
    "profile_of",
    "save_bundle_atomic",
]
