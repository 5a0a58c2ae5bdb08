"""logscan's second evaluation corpus (issue 12), independent of ``tools/samplegen``.

:mod:`.kinds` holds the drive object classes, :mod:`.world` the drives (the fixed fit/eval
split), :mod:`.tasks` the manipulation episodes, :mod:`.render` draws the frames,
:mod:`.generate` turns what is in view into perception messages in conventions
the samples do not use, and :mod:`.write` writes ROS 2 MCAP files and the labels.
The contextual family (ordinary objects in unusual situations) has a camera model
(:mod:`.camera`), its classes (:mod:`.ctxkinds`), scene builders (:mod:`.ctxscenes`),
drives (:mod:`.ctxdrives`), episodes (:mod:`.ctxtasks`), frames (:mod:`.ctxrender`) and
writer (:mod:`.ctxwrite`).
"""

from __future__ import annotations

from logscan_evalgen.generate import generate

__all__ = ["generate"]
