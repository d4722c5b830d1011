"""Which of the drone's geoms touched what, and when: the world's contact record.

A grasp is won or lost in the last centimetres, and a miss often starts with a touch long
before the planned grasp (the hook's tip on the ring's rim, the rod on the payload's post).
:class:`ContactRecorder` reads MuJoCo's contact list after every world period and keeps one
:class:`ContactEpisode` per pair of geoms (one of the drone's, one of another part) for as
long as they touch, with gaps of up to ``merge_gap_s`` merged: a rim bounced along for a
few milliseconds is one episode, not twenty. It only reads ``data.contact``; nothing in the
simulation changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from groundstation.twin.world import DRONE, LOAD, World


@dataclass(frozen=True)
class ContactEpisode:
    """One stretch of time during which a drone geom touched another part's geom.

    Attributes
    ----------
    drone_geom, other_geom
        Geom names, e.g. ``"drone/hook_tip"`` and ``"load/ring_3"`` (the first is the
        watched part's).
    first_s, last_s
        World time of the first and the last contact seen [s].
    depth_m
        Deepest penetration of the pair's contacts over the episode [m] (MuJoCo's
        ``contact.dist``, negative inside; read after the collision stage, where it is
        current, unlike the constraint forces of a step not yet taken).
    """

    drone_geom: str
    other_geom: str
    first_s: float
    last_s: float
    depth_m: float

    @property
    def on_payload(self) -> bool:
        """The other geom belongs to the payload."""
        return self.other_geom.startswith(LOAD)

    def as_dict(self, time_offset_s: float = 0.0) -> dict:
        """As plain JSON types, its times moved by ``time_offset_s`` [s]."""
        return {
            "drone_geom": self.drone_geom,
            "other_geom": self.other_geom,
            "on_payload": self.on_payload,
            "first_s": round(self.first_s + time_offset_s, 6),
            "last_s": round(self.last_s + time_offset_s, 6),
            "depth_m": round(self.depth_m, 6),
        }


class ContactRecorder:
    """Record the contacts between the drone's geoms and every other part's (module docstring).

    Parameters
    ----------
    world
        The world to read.
    part
        Name prefix of the part whose geoms are watched (the drone; ``probe/`` in tests).
    merge_gap_s
        A pair seen again within this long of its last contact continues its episode [s].
    """

    def __init__(self, world: World, part: str = DRONE, merge_gap_s: float = 0.02) -> None:
        self.world = world
        self.merge_gap_s = float(merge_gap_s)
        model = world.model
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}"
                 for g in range(model.ngeom)]  # fmt: skip
        self._names = names
        self._drone = np.array([name.startswith(part) for name in names])
        self._open: dict[tuple[int, int], list[float]] = {}
        """(drone geom, other geom) → [first, last, depth] of its running episode."""
        self._closed: list[ContactEpisode] = []

    def update(self) -> None:
        """Read the world's current contacts; call after every period."""
        data = self.world.data
        now = float(data.time)
        n = data.ncon
        if n:
            g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
            d1, d2 = self._drone[g1], self._drone[g2]
            for i in np.flatnonzero(d1 != d2).tolist():
                pair = (int(g1[i]), int(g2[i])) if d1[i] else (int(g2[i]), int(g1[i]))
                depth = max(-float(data.contact.dist[i]), 0.0)
                episode = self._open.get(pair)
                if episode is None:
                    self._open[pair] = [now, now, depth]
                else:
                    episode[1], episode[2] = now, max(episode[2], depth)
        for pair, (first, last, depth) in list(self._open.items()):
            if now - last > self.merge_gap_s:
                self._closed.append(self._episode(pair, first, last, depth))
                del self._open[pair]

    def _episode(self, pair: tuple[int, int], first: float, last: float, depth: float):
        return ContactEpisode(self._names[pair[0]], self._names[pair[1]], first, last, depth)

    @property
    def episodes(self) -> list[ContactEpisode]:
        """Every episode so far, the running ones included, in the order they began."""
        running = [self._episode(pair, *values) for pair, values in self._open.items()]
        return sorted(self._closed + running, key=lambda e: (e.first_s, e.drone_geom))
