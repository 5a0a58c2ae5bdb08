"""The cascade policy: which frames the LLM is asked about (``pipeline.policies``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from logscan.pipeline.policies import Cascade


@dataclass
class Det:
    offset_: float
    kind: str


def test_cascade_asks_about_unscored_past_threshold_and_near_text_scores() -> None:
    dets = {"img": Det(1.0, "image"), "txt": Det(1.0, "text")}
    c = Cascade(margin=0.8)
    assert c.worth_asking({"img": np.nan, "txt": 0.1}, dets)  # type: ignore[arg-type]
    assert c.worth_asking({"img": 1.5, "txt": 0.1}, dets)  # type: ignore[arg-type]
    assert c.worth_asking({"img": 0.1, "txt": 0.85}, dets)  # type: ignore[arg-type]
    assert not c.worth_asking({"img": 0.85, "txt": 0.5}, dets)  # type: ignore[arg-type]
