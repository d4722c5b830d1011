"""Where the hook's cup was against the payload's loop at the planned grasp.

A grasp is won or lost by the cup's offset in the loop's own frame: the loop lies in the
payload's body y–z plane, so *along* (body x) is through the loop, *across* (body y) is
sideways in its plane and *up* (body z) is up its plane; the margins are a few millimetres
up and about 1.5 cm across. :class:`MissRecorder` keeps the last fraction of a second of
mocap frames (their exposure times) and interpolates the offset at the planned instant,
rather than taking whichever frame arrived first after it.
"""

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LoopMiss:
    """The cup minus the loop's centre in the loop's frame [m] (module docstring)."""

    along: float
    across: float
    up: float

    @property
    def distance(self) -> float:
        """|cup − loop centre| [m]."""
        return float(np.linalg.norm([self.along, self.across, self.up]))

    def as_dict(self) -> dict[str, float]:
        return {"along": self.along, "across": self.across, "up": self.up}


class MissRecorder:
    """The last ``span_s`` of (exposure time, cup, loop centre, payload rotation)."""

    def __init__(self, span_s: float = 0.5) -> None:
        self.span_s = span_s
        self._samples: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = deque()

    def add(self, t: float, cup: np.ndarray, ring: np.ndarray, rotation: np.ndarray) -> None:
        """One frame: times [s] increasing; ``rotation`` the payload's body-to-world (3, 3)."""
        samples = self._samples
        if samples and t <= samples[-1][0]:
            return
        samples.append((t, np.asarray(cup, float), np.asarray(ring, float), rotation))
        while samples and samples[0][0] < t - self.span_s:
            samples.popleft()

    def at(self, t: float) -> LoopMiss | None:
        """The offset at ``t`` [s], linear between the frames around it; None when ``t`` is
        not inside the frames kept."""
        samples = self._samples
        times = [s[0] for s in samples]
        if len(times) < 2 or not times[0] <= t <= times[-1]:
            return None
        i = min(int(np.searchsorted(times, t, side="right")), len(times) - 1)
        (t0, cup0, ring0, rot0), (t1, cup1, ring1, rot1) = samples[i - 1], samples[i]
        w = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
        offset = (1 - w) * (cup0 - ring0) + w * (cup1 - ring1)
        along, across, up = (rot0 if w < 0.5 else rot1).T @ offset
        return LoopMiss(float(along), float(across), float(up))
