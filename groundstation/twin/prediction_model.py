"""The digital twin's MuJoCo model: the world's, made lighter (paper Sec. III-A, lab §8).

:class:`PredictionModel` says how: cheaper tyres and contacts (which change the physics a
little, and cost forecast error against the world) and leaner bookkeeping (which changes
nothing but rounding). ``groundstation bench twin`` measures what each costs and saves.

Where a rough-ground forecast's time goes (17 s on the rough terrain of seed 2, instructions
of ``mj_step`` counted by callgrind; the world's bookkeeping → this model's): the constraint
solver 70 % → 66 % (Newton takes 4–5 iterations per step there against one or two on the
plane, and each updates the cone Hessian for the payload's corners sliding on the plate:
31 % → 17 % with the sparse factor), the position stage 23 % → 26 % (collision 12 %, of
which the tyres against the height field's prisms 5–7 %), the rest kinematics, inertia and
the implicit integrator; 1.26 → 1.00 G instructions in all (flat: 0.65 → 0.55 G). The
controller in Python, run every 25 ms as on the UGV, and the restoring and sampling add
about 26 ms to the 17 s forecast: a sixth of its time on rough ground, a third on flat.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from groundstation.errors import ConfigError
from groundstation.twin.bodies import Collision, Contact
from groundstation.twin.parts_ugv import payload_part
from groundstation.twin.terrain import add_ground_plane
from groundstation.twin.world import LOAD, UGV, WorldConfig

TYRES = ("sphere", "cylinder")
PAYLOADS = ("fixed", "free")
CONES = ("elliptic", "pyramidal")


@dataclass(frozen=True)
class PredictionModel:
    """How the twin's MuJoCo model is lighter than the world it predicts.

    The twin runs the world's parts (:func:`~groundstation.twin.world.build_spec`) with these
    changes; :meth:`full` keeps the world's model. ``groundstation bench twin`` measures what
    each costs in forecast error against the world and what it saves in time.

    Attributes
    ----------
    tyres : str
        ``"sphere"``: each tyre a sphere of the wheel's radius (one contact point, and a
        cheap collision with the height field's prisms); ``"cylinder"``: the world's tyres.
    payload : str
        ``"free"``: on its free joint, standing on the plate by contact, as in the world;
        ``"fixed"``: riding on the trailer where it was measured, as part of the rear frame
        (six degrees of freedom and the box contacts fewer, 1.3–1.5x faster on rough ground,
        but it cannot slide or rock on the plate, which on some rough terrains it does by
        5–10 cm in 10 s: forecast errors of 8 cm where the free payload gives 3 cm).
    flat_plane : bool
        While no terrain part is known, the tyres roll on a plane at z = 0 instead of the
        flat height field (the same ground, a far cheaper collision).
    cone : str
        Friction cone of the contacts: ``"elliptic"`` (the world's) or ``"pyramidal"``
        (1.3x faster, but on rough ground the forecast errors double).
    tyre_condim : int
        Contact dimensionality of the tyres: 6 (the world's: sliding, torsional and rolling
        friction) or 3 (sliding friction only: 1.3x faster on rough ground, 0.5 cm more
        error there).
    single_geom_bodies : bool
        Give every body at most one collision geom, so that each body pair is one geom pair
        and collision needs no mid-phase tree: the loop's and post's geoms are left out
        (they touch only the hook, which the twin has not; the ring centre is a site and the
        payload's inertia is explicit) and the ground plane moves onto a static body of its
        own, away from the height field. The same contacts: 4 % fewer instructions per rough
        step, 10 % per flat one.
    lean_solver : bool
        Constraint-solver bookkeeping fitted to this model: no search for constraint islands
        (the payload standing on the plate couples car and trailer into one), and the
        constraint Jacobian sparse on the height field (where the Newton solver's cone
        Hessian updates are cheaper on the sparse factor) but dense on the plane (one or two
        Newton iterations, where the sparse bookkeeping costs more than it saves). The same
        solution to rounding: 17 % fewer instructions per rough step, 5 % per flat one.
    """

    tyres: str = "sphere"
    payload: str = "free"
    flat_plane: bool = True
    cone: str = "elliptic"
    tyre_condim: int = 3
    single_geom_bodies: bool = True
    lean_solver: bool = True

    def __post_init__(self) -> None:
        if self.tyres not in TYRES:
            raise ConfigError(f"PredictionModel.tyres must be one of {TYRES}, got {self.tyres!r}")
        if self.tyre_condim not in (3, 6):
            raise ConfigError(
                f"PredictionModel.tyre_condim must be 3 or 6, got {self.tyre_condim!r}"
            )
        if self.cone not in CONES:
            raise ConfigError(f"PredictionModel.cone must be one of {CONES}, got {self.cone!r}")
        if self.payload not in PAYLOADS:
            raise ConfigError(
                f"PredictionModel.payload must be one of {PAYLOADS}, got {self.payload!r}"
            )

    @classmethod
    def full(cls) -> PredictionModel:
        """The world's own model."""
        return cls(
            tyres="cylinder",
            payload="free",
            flat_plane=False,
            cone="elliptic",
            tyre_condim=6,
            single_geom_bodies=False,
            lean_solver=False,
        )

    def jacobian(self, plane: bool) -> mujoco.mjtJacobian:
        """How the constraint Jacobian is stored with the tyres on the plane or on the
        height field (``lean_solver``; otherwise MuJoCo's choice by size, as in the world)."""
        if not self.lean_solver:
            return mujoco.mjtJacobian.mjJAC_AUTO
        return mujoco.mjtJacobian.mjJAC_DENSE if plane else mujoco.mjtJacobian.mjJAC_SPARSE

    def edit(self, world: WorldConfig):
        """The ``MjSpec`` edit that makes the world's spec this model (for :class:`World`)."""

        def edit(spec: mujoco.MjSpec) -> None:
            if self.cone == "pyramidal":
                spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
            if self.lean_solver:
                spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND
            for geom in spec.geoms:
                if geom.name.startswith(UGV + "tyre_"):
                    geom.condim = self.tyre_condim
            if self.tyres == "sphere":
                for geom in spec.geoms:
                    if geom.name.startswith(UGV + "tyre_"):
                        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
                        geom.size = [geom.size[0], 0.0, 0.0]
                        geom.fromto = np.full(6, np.nan)
            if self.payload == "fixed":
                spec.delete(spec.body(LOAD + "body"))
                part = payload_part(world.payload, world.contact)
                part.delete(part.joint("free"))
                shell = part.geom("shell")
                shell.conaffinity = int(shell.conaffinity) & ~int(Collision.TERRAIN)
                frame = spec.body(UGV + "trailer").add_frame()
                spec.attach(part, prefix=LOAD, frame=frame)
            if self.single_geom_bodies:
                _drop_loop_geoms(spec)
                _ground_on_its_own_body(spec, world.contact)

        return edit


def _drop_loop_geoms(spec: mujoco.MjSpec) -> None:
    """Delete the geoms of the payload's loop and post (only the hook collides with them)."""
    for geom in list(spec.geoms):
        if geom.name == LOAD + "post" or geom.name.startswith(LOAD + "ring_"):
            spec.delete(geom)


def _ground_on_its_own_body(spec: mujoco.MjSpec, contact: Contact) -> None:
    """Move the ground plane from the world body, which keeps the height field, onto a
    static body ``ground`` of its own (same pose, shape and contact parameters)."""
    spec.delete(spec.geom("ground"))
    add_ground_plane(spec.worldbody.add_body(name="ground"), contact)
