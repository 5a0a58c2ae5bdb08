"""The background vocabulary: what is ordinary beyond the user's nominal logs.

``vocabulary/background.toml`` (package data) lists ordinary object classes from
public datasets' class lists (COCO, Cityscapes, Mapillary Vistas, nuScenes; the sources
are named in the file) in groups, each with the placements where the group is
ordinary. :func:`background_phrases` turns a profile's groups into phrases
("mailbox", "mailbox by the road", ...) that the embedding detector adds to its
nominal phrase bank with a margin, so that a benign object missing from a small
nominal set is not novel for that alone, while the same class in a place its
group is not ordinary in ("cow in the ego lane") still is.
"""

from __future__ import annotations

import re
import sys
from functools import cache
from importlib import resources
from pathlib import Path

from logscan.errors import DetectorError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: The shipped file (package data).
SHIPPED = "vocabulary/background.toml"
#: The lists a group may carry its classes in (one per source).
SOURCE_KEYS = ("coco", "cityscapes", "vistas", "nuscenes", "classes")


def _clean(name: str) -> str:
    """``traffic sign (front)`` -> ``traffic sign``, ``traffic_cone`` -> ``traffic cone``;
    lower case, single spaces."""
    return re.sub(r"[\s_]+", " ", re.sub(r"\(.*?\)", " ", name)).strip().lower()


@cache
def _load(path: str) -> dict[str, dict[str, dict[str, list[str]]]]:
    try:
        if path == SHIPPED:
            text = resources.files("logscan.detectors").joinpath(SHIPPED).read_text("utf-8")
        else:
            text = Path(path).read_text("utf-8")
        data = tomllib.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise DetectorError(f"{path!r}: cannot read background vocabulary: {err}") from err
    out: dict[str, dict[str, dict[str, list[str]]]] = {}
    for profile, groups in data.items():
        if not isinstance(groups, dict):
            raise DetectorError(f"{path!r}: [{profile}] must be a table of groups")
        for gname, group in groups.items():
            if not isinstance(group, dict) or not isinstance(group.get("placements", []), list):
                raise DetectorError(f"{path!r}: [{profile}.{gname}] needs a placements list")
            classes = sorted(
                {_clean(str(c)) for k in SOURCE_KEYS for c in group.get(k, []) if _clean(str(c))}
            )
            if not classes:
                raise DetectorError(f"{path!r}: [{profile}.{gname}] lists no classes")
            out.setdefault(profile, {})[gname] = {
                "classes": classes,
                "placements": [str(p).strip() for p in group.get("placements", [""])],
            }
    return out


def background_groups(profile: str, path: str | None = None) -> dict[str, dict[str, list[str]]]:
    """The groups (classes, placements) of ``profile``; empty when the file has none."""
    return _load(path or SHIPPED).get(profile, {})


def background_entries(profile: str, path: str | None = None) -> list[tuple[str, str]]:
    """(class, phrase) for every class of the profile's groups in every placement of its
    group, sorted and unique."""
    out = set()
    for group in background_groups(profile, path).values():
        for c in group["classes"]:
            for p in group["placements"]:
                out.add((c, f"{c} {p}".strip()))
    return sorted(out)


def background_phrases(
    profile: str, path: str | None = None, known: frozenset[str] | set[str] = frozenset()
) -> list[str]:
    """The background phrases, leaving out every class in ``known`` (the nominal data's
    own labels, lower case: where the nominal logs have a class, they alone say where it
    is ordinary)."""
    return sorted({p for c, p in background_entries(profile, path) if c not in known})


__all__ = ["SHIPPED", "background_entries", "background_groups", "background_phrases"]
