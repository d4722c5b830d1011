"""Did the hook grasp the payload? Decided from the world's state alone (lab §16 pitfall 19).

The payload counts as **grasped** once, for ``hold`` seconds without a break,

1. it is *lifted clear of the trailer*: no payload geom touches the trailer plate, and either
   the lowest corner of its shell is at least ``clearance`` above the plate's top plane or
   the shell is no longer over the plate at all (carried off to the side, where the plate's
   plane means nothing), and
2. it *moves with the hook*: the ring centre is within ``capture_distance`` of the hook's
   cup and their velocities differ by less than ``speed_tolerance``.

The grasp time is the start of that interval. Nothing here touches the simulation: no weld,
no equality, no attach; the detector only reads positions and contacts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from groundstation.errors import ConfigError
from groundstation.twin.world import LOAD, UGV, World


@dataclass(frozen=True)
class GraspCriteria:
    """Thresholds of the grasp test."""

    clearance: float = 0.02
    """Least height of the payload's lowest shell corner above the plate's top plane [m]."""
    capture_distance: float = 0.05
    """Greatest distance from the ring centre to the hook's cup site [m]."""
    speed_tolerance: float = 0.3
    """Greatest difference between ring-centre and hook velocities [m/s]."""
    hold: float = 0.1
    """How long both conditions must hold without a break [s]."""

    def __post_init__(self) -> None:
        for name in ("clearance", "capture_distance", "speed_tolerance", "hold"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"GraspCriteria.{name} must be positive")


@dataclass(frozen=True)
class GraspStatus:
    """What the detector has seen so far.

    Attributes
    ----------
    grasped : bool
        The grasp conditions held for ``hold`` seconds at some time.
    time : float or None
        Start of the first such interval [s, simulation time].
    lifted : bool
        Condition 1 holds now.
    with_hook : bool
        Condition 2 holds now.
    lift_height : float
        Height of the payload's lowest shell corner above the plate plane now [m].
    hook_distance : float
        Ring centre to hook cup now [m].
    """

    grasped: bool
    time: float | None
    lifted: bool
    with_hook: bool
    lift_height: float
    hook_distance: float


def _length(v: np.ndarray) -> float:
    """‖v‖ of a 3-vector: ``sqrt(v·v)``, the value ``np.linalg.norm`` computes, without its
    wrapper's overhead."""
    return math.sqrt(v.dot(v))


class GraspDetector:
    """Watch a world and report when the payload has been grasped.

    Parameters
    ----------
    world : World
    hook : str
        Name prefix of the hook head whose ``hook_cup`` site is watched (``"drone/"`` for
        the drone's hook, ``"probe/"`` for the kinematic probe).
    criteria : GraspCriteria
    """

    def __init__(self, world: World, hook: str, criteria: GraspCriteria | None = None) -> None:
        self.world = world
        self.criteria = criteria or GraspCriteria()
        model = world.model
        self._cup = model.site(hook + "hook_cup").id
        self._ring = model.site(LOAD + "ring_centre").id
        self._plate = model.geom(UGV + "plate").id
        self._seat = model.site(UGV + "payload_seat").id
        load_body = model.body(LOAD + "body").id
        self._load_geoms = {g for g in range(model.ngeom) if model.geom_bodyid[g] == load_body}
        shell = model.geom(LOAD + "shell")
        half = model.geom_size[shell.id]
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        self._shell = shell.id
        self._corners = signs * half
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None
        self._since: float | None = None
        self._grasp_time: float | None = None
        self._hook: tuple[bool, float] = (False, math.inf)
        self._status: GraspStatus | None = GraspStatus(False, None, False, False, 0.0, np.inf)

    def _touches_plate(self) -> bool:
        d = self.world.data
        n = d.ncon
        if n == 0:
            return False
        plate, load = self._plate, self._load_geoms
        contacts = d.contact
        for g1, g2 in zip(contacts.geom1[:n].tolist(), contacts.geom2[:n].tolist(), strict=True):
            if (g1 == plate or g2 == plate) and (g1 in load or g2 in load):
                return True
        return False

    def _shell_corners(self) -> np.ndarray:
        """The payload shell's eight corners [m, inertial], (8, 3)."""
        d = self.world.data
        return d.geom_xpos[self._shell] + self._corners @ d.geom_xmat[self._shell].reshape(3, 3).T

    def _over_plate(self, corners: np.ndarray | None = None) -> bool:
        """Whether any corner of the payload's shell lies over the plate's rectangle."""
        d = self.world.data
        corners = self._shell_corners() if corners is None else corners
        plate_rot = d.geom_xmat[self._plate].reshape(3, 3)
        local = (corners - d.geom_xpos[self._plate]) @ plate_rot
        half = self.world.model.geom_size[self._plate]
        return bool((np.abs(local[:, 0:2]) <= half[0:2]).all(axis=1).any())

    def _lift_height(self, corners: np.ndarray | None = None) -> float:
        d = self.world.data
        corners = self._shell_corners() if corners is None else corners
        normal = d.site_xmat[self._seat].reshape(3, 3)[:, 2]
        return float(((corners - d.site_xpos[self._seat]) @ normal).min())

    def update(self) -> None:
        """Read the world's current state; call after every step (or at a fixed rate).

        The hook's test runs each time; the lift tests (the shell's corners against the
        plate) only while the hook holds the ring, the only time they can decide a grasp.
        :attr:`status` computes them from the world when it is read between, so read it
        before the world steps again. The 3-vector distances are written out (``math.sqrt``
        of the sum of squares, as ``np.linalg.norm``)."""
        d = self.world.data
        t = float(d.time)
        cup, ring = d.site_xpos[self._cup].copy(), d.site_xpos[self._ring].copy()
        if self._prev is None or t <= self._prev[0]:
            rel_speed = np.inf
        else:
            t0, cup0, ring0 = self._prev
            rel_speed = _length((ring - ring0) - (cup - cup0)) / (t - t0)
        self._prev = (t, cup, ring)
        c = self.criteria
        distance = _length(ring - cup)
        with_hook = distance <= c.capture_distance and rel_speed <= c.speed_tolerance
        self._hook = (with_hook, distance)
        self._status = None
        if not with_hook:
            self._since = None
            return
        status = self.status
        if status.lifted:
            if self._since is None:
                self._since = t
            if self._grasp_time is None and t - self._since >= c.hold - 1e-12:
                self._grasp_time = self._since
                self._status = replace(status, grasped=True, time=self._grasp_time)
        else:
            self._since = None

    @property
    def status(self) -> GraspStatus:
        """What the detector has seen, with the lift tests of the world's current state."""
        if self._status is None:
            corners = self._shell_corners()
            height = self._lift_height(corners)
            clear = height >= self.criteria.clearance or not self._over_plate(corners)
            with_hook, distance = self._hook
            self._status = GraspStatus(
                grasped=self._grasp_time is not None,
                time=self._grasp_time,
                lifted=clear and not self._touches_plate(),
                with_hook=with_hook,
                lift_height=height,
                hook_distance=distance,
            )
        return self._status
