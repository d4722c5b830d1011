"""Rough terrain as a MuJoCo height field, revealed part by part (paper Sec. VI).

The terrain is a uniform grid of nodes (spacing 0.25 m) whose heights are drawn uniformly
from [0, 0.12] m; MuJoCo joins the nodes by flat triangular facets. The grid is split into
``parts_x × parts_y`` rectangular blocks of nodes (six parts by default, as in the paper).
A part that is not revealed lies flat at z = 0; revealing it writes its heights into the
compiled model's ``hfield_data``, which MuJoCo's collision reads at every step (a viewer
would also need ``mjr_uploadHField``).

Frames: the height field's origin is the inertial origin; node (row i, column j) lies at
x = −half_x + j·spacing, y = −half_y + i·spacing (MuJoCo's layout: rows along y).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from groundstation.errors import ConfigError
from groundstation.twin.bodies import Collision, Contact, TerrainSpec


class Terrain:
    """The random terrain of one scenario: all its heights, and which parts are revealed.

    Parameters
    ----------
    spec : TerrainSpec
        Grid and height range.
    seed : int or None
        Seed of the heights; ``None`` makes a flat terrain (every node at 0).
    """

    def __init__(self, spec: TerrainSpec | None = None, seed: int | None = 0) -> None:
        self.spec = spec or TerrainSpec()
        nrow, ncol = self.spec.nodes
        if seed is None:
            self._heights = np.zeros((nrow, ncol))
        else:
            rng = np.random.default_rng(seed)
            self._heights = rng.uniform(0.0, self.spec.height_max, size=(nrow, ncol))
        rows = np.array_split(np.arange(nrow), self.spec.parts_y)
        cols = np.array_split(np.arange(ncol), self.spec.parts_x)
        self._part = np.empty((nrow, ncol), dtype=int)
        for i, r in enumerate(rows):
            for j, c in enumerate(cols):
                self._part[np.ix_(r, c)] = i * self.spec.parts_x + j
        self._revealed: set[int] = set()

    @property
    def n_parts(self) -> int:
        """Number of parts."""
        return self.spec.parts_x * self.spec.parts_y

    @property
    def revealed(self) -> frozenset[int]:
        """Indices of the parts revealed so far."""
        return frozenset(self._revealed)

    def node_heights(self, revealed_only: bool = True) -> np.ndarray:
        """Node heights [m], shape (rows along y, columns along x).

        With ``revealed_only`` the nodes of unrevealed parts are 0, as the world shows them."""
        if not revealed_only:
            return self._heights.copy()
        mask = np.isin(self._part, list(self._revealed))
        return np.where(mask, self._heights, 0.0)

    def part_at(self, x: float, y: float) -> int:
        """Index of the part whose nodes are nearest to (x, y) [m; inertial]."""
        hx, hy = self.spec.half_extent
        j = int(np.clip(round((x + hx) / self.spec.spacing), 0, self._part.shape[1] - 1))
        i = int(np.clip(round((y + hy) / self.spec.spacing), 0, self._part.shape[0] - 1))
        return int(self._part[i, j])

    def parts_under(self, x: float, y: float, margin: float = 0.0) -> set[int]:
        """Parts owning a corner of a grid cell that meets the square (x, y) ± ``margin``
        [m; inertial] (``margin`` 0: the cell that contains (x, y)).

        Revealing any of them changes the ground there; reveal a part only when no wheel
        stands on it (a wheel's footprint reaches its radius from its centre), or the
        wheel ends up inside the new ground (:meth:`groundstation.twin.world.World.reveal`
        lifts the vehicle clear then)."""
        hx, hy = self.spec.half_extent
        nrow, ncol = self._part.shape
        h = self.spec.spacing

        def cells(u: float, half: float, n: int) -> tuple[int, int]:
            lo = min(max(math.floor((u - margin + half) / h), 0), n - 2)
            hi = min(max(math.floor((u + margin + half) / h), 0), n - 2)
            return lo, hi

        j0, j1 = cells(x, hx, ncol)
        i0, i1 = cells(y, hy, nrow)
        return {int(p) for p in self._part[i0 : i1 + 2, j0 : j1 + 2].reshape(-1)}

    def add_to(self, spec: mujoco.MjSpec, contact: Contact | None = None) -> None:
        """Add the height field ``terrain``, its geom ``terrain`` and a ``ground`` plane to a spec.

        The field starts flat; call :meth:`apply` on the compiled model to show the revealed
        parts.
        """
        contact = contact or Contact()
        nrow, ncol = self.spec.nodes
        hx, hy = self.spec.half_extent
        spec.add_hfield(
            name="terrain",
            size=[hx, hy, self.spec.height_max, self.spec.base_thickness],
            nrow=nrow,
            ncol=ncol,
            userdata=[0.0] * (nrow * ncol),
        )
        spec.worldbody.add_geom(
            name="terrain",
            type=mujoco.mjtGeom.mjGEOM_HFIELD,
            hfieldname="terrain",
            contype=int(Collision.TERRAIN),
            conaffinity=int(Collision.WHEEL | Collision.PAYLOAD | Collision.HOOK | Collision.DRONE),
            condim=3,
            friction=contact.ground_friction,
            solimp=contact.solimp,
            rgba=[0.45, 0.4, 0.35, 1],
        )
        add_ground_plane(spec.worldbody, contact)

    def apply(self, model: mujoco.MjModel, name: str = "terrain") -> None:
        """Write the revealed heights into ``model.hfield_data`` of height field ``name``."""
        hf = model.hfield(name)
        nrow, ncol = self.spec.nodes
        if (int(hf.nrow[0]), int(hf.ncol[0])) != (nrow, ncol):
            raise ConfigError(
                f"height field {name!r} is {hf.nrow[0]}x{hf.ncol[0]}, terrain is {nrow}x{ncol}"
            )
        adr = int(model.hfield_adr[hf.id])
        normalized = self.node_heights() / self.spec.height_max
        model.hfield_data[adr : adr + nrow * ncol] = normalized.reshape(-1)

    def reveal(self, part: int, model: mujoco.MjModel | None = None) -> None:
        """Reveal part ``part`` and, if a compiled ``model`` is given, write it into the model."""
        if not 0 <= part < self.n_parts:
            raise ConfigError(f"terrain part must be in [0, {self.n_parts}), got {part!r}")
        self._revealed.add(int(part))
        if model is not None:
            self.apply(model)


def add_ground_plane(parent: mujoco.MjsBody, contact: Contact) -> None:
    """Add the flat ground beyond the height field, a little below its zero level so that the
    two never both touch a wheel on the field, as geom ``ground`` of body ``parent``."""
    parent.add_geom(
        name="ground",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        pos=[0, 0, -0.005],
        size=[0, 0, 1],
        contype=int(Collision.TERRAIN),
        conaffinity=int(Collision.WHEEL | Collision.PAYLOAD | Collision.HOOK | Collision.DRONE),
        condim=3,
        friction=contact.ground_friction,
        solimp=contact.solimp,
        rgba=[0.3, 0.35, 0.3, 1],
    )
