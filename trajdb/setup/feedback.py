"""What the wind feedback of every simulator shares in its ``[feedback]`` section.

Algorithm 1 (:class:`~trajdb.setup.saltation.FeedbackConfig`) and the
discrete-event simulation (:class:`~trajdb.setup.samplers.DESFeedbackConfig`)
both average the counted grain-borne stress exponentially
(:mod:`trajdb.simulate.feedback`); the time constant of that average is
declared here, once, and both sections inherit it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from trajdb.setup.schema import Section, number

__all__ = ["StressAveraging"]


@dataclass(frozen=True)
class StressAveraging(Section):
    """The averaging of the grain-borne stress tau_p (Kok & Renno 2009 feedback), ``[feedback]``."""

    SECTION = "feedback"
    relax_time: float = number(0.1, units="s", lo=0.0,
                               doc="time constant of the exponential average of tau_p (0: no averaging)")

    def averaging_items(self) -> dict[str, Any]:
        """The fields of :class:`StressAveraging` of this section, to give another simulator the same averaging."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(StressAveraging)}
