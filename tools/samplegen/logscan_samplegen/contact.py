"""The contact sheet: one labelled frame per scenario, so a reader sees the samples without tools."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from logscan_samplegen.results import LogResult

TILE_W, TILE_H, LABEL_H, COLS = 320, 240, 22, 4


def _title(res: LogResult) -> str:
    spec = res.spec
    variant = spec.variant
    if spec.domain == "driving":
        return f"{spec.scenario.replace('_', ' ')}" + (f": {variant}" if variant else "")
    return (
        f"{spec.scenario.replace('_', ' ')}"
        + (f": {variant}" if variant else "")
        + f" ({spec.block_color} blocks)"
    )


def write_contact_sheet(results: Sequence[LogResult]) -> bytes:
    """PNG bytes of a grid with the first evaluated log of each scenario/variant."""
    picked: dict[tuple[str, str], LogResult] = {}
    for res in results:
        if res.spec.is_nominal_set:
            continue
        key = (res.spec.scenario, res.spec.variant if res.spec.domain == "driving" else "")
        picked.setdefault(key, res)
    if not picked:
        picked = {(r.spec.scenario, r.spec.name): r for r in results[:1]}
    tiles = []
    for res in picked.values():
        img = cv2.resize(res.preview, (TILE_W, TILE_H), interpolation=cv2.INTER_AREA)
        bar = np.full((LABEL_H, TILE_W, 3), 25, dtype=np.uint8)
        title = _title(res)
        (tw, _th), _ = cv2.getTextSize(title, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        size = min(0.4, 0.4 * (TILE_W - 10) / tw)
        cv2.putText(
            bar, title, (5, 15), cv2.FONT_HERSHEY_SIMPLEX, size, (255, 255, 255), 1, cv2.LINE_AA
        )
        tiles.append(np.vstack([bar, img]))
    blank = np.full_like(tiles[0], 255)
    while len(tiles) % COLS:
        tiles.append(blank)
    rows = [np.hstack(tiles[i : i + COLS]) for i in range(0, len(tiles), COLS)]
    sheet = np.vstack(rows)
    ok, buf = cv2.imencode(
        ".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9]
    )
    if not ok:
        raise ValueError("cv2.imencode failed to encode the contact sheet")
    return bytes(buf)


__all__ = ["write_contact_sheet"]
