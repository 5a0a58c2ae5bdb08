"""logscan's second evaluation corpus (issue 12), independent of ``tools/samplegen``.

:mod:`.kinds` holds the drive object classes, :mod:`.world` the drives (the fixed fit/eval
split), :mod:`.tasks` the manipulation episodes, :mod:`.render` draws the frames,
:mod:`.generate` turns what is in view into perception messages in conventions
the samples do not use, and :mod:`.write` writes ROS 2 MCAP files and the labels.
"""

from __future__ import annotations

from logscan_evalgen.generate import generate

__all__ = ["generate"]
