"""The quadrotor with its hook rod, as a ``mujoco.MjSpec`` part.

Frames: the part's body frame is the drone's body frame (origin at the CoM, x forward, y left,
z up). The rotors, their sites and thrust actuators, are those of
:mod:`groundstation.model.rotors` (names, positions, yaw signs), in its mixer order.

The hook rod hangs from a 2-DoF universal joint at the CoM: the outer hinge ``hook_y`` about
body y (angle β), then the inner hinge ``hook_x`` about the rotated x (angle α), so that with
the drone level the rod direction is q = R_y(β) R_x(α) (0, 0, −1) =
[−cos α sin β, sin α, −cos α cos β] (paper eq. 2b). The rod is massless; the hook mass sits
at the rod end (L from the joint), where the hook head is
(:class:`~groundstation.model.params.HookHead`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from groundstation.model.params import HookHead, HookRod, Quadrotor
from groundstation.model.rotors import ROTOR_NAMES, YAW_SIGNS, RotorLimits, rotor_positions
from groundstation.twin.bodies import Collision, Contact


def add_hook_head(
    body: mujoco.MjsBody,
    head: HookHead,
    contact: Contact,
    origin=(0.0, 0.0, 0.0),
) -> None:
    """Add the open-J hook head's capsules and sites to ``body``.

    Parameters
    ----------
    body : mujoco.MjsBody
        Body that carries the head; its axes are the hook frame (z up along the rod).
    head : HookHead
    contact : Contact
    origin : array_like
        Position of the hook frame's origin (the rod end) in ``body`` [m].

    Geoms ``hook_stem``, ``hook_bar``, ``hook_tip``; sites ``hook_cup`` (the middle of the
    cup, where the loop's bar sits when grasped) and ``hook_bottom``.
    """
    o = np.asarray(origin, dtype=float)
    zb = head.bar_height
    segments = {
        "hook_stem": ((0.0, 0.0, 0.0), (0.0, 0.0, zb)),
        "hook_bar": ((0.0, 0.0, zb), (head.bar_length, 0.0, zb)),
        "hook_tip": (
            (head.bar_length, 0.0, zb),
            (head.bar_length + head.tip_forward, 0.0, zb + head.tip_rise),
        ),
    }
    for name, (a, b) in segments.items():
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=np.concatenate([o + a, o + b]),
            size=[head.radius, 0, 0],
            contype=int(Collision.HOOK),
            conaffinity=int(Collision.PAYLOAD | Collision.TERRAIN),
            condim=3,
            friction=contact.hook_friction,
            solref=contact.hook_solref,
            solimp=contact.solimp,
            mass=0.0,
            rgba=[0.85, 0.6, 0.1, 1],
        )
    body.add_site(name="hook_cup", pos=o + np.array(head.cup))
    body.add_site(name="hook_bottom", pos=o + np.array([0.0, 0.0, zb]))


def quadrotor_part(
    quad: Quadrotor | None = None,
    hook: HookRod | None = None,
    head: HookHead | None = None,
    rotors: RotorLimits | None = None,
    contact: Contact | None = None,
) -> mujoco.MjSpec:
    """Build the quadrotor with its hook rod as an ``MjSpec`` (attach it with a prefix).

    Parameters
    ----------
    quad, hook, head, rotors, contact
        Physical parameters; defaults when omitted.

    Returns
    -------
    mujoco.MjSpec
        Named elements: body ``body`` with free joint ``free`` and site ``com``; rotor sites
        ``rotor_<name>`` and actuators ``thrust_<name>`` (control = commanded thrust [N],
        first-order lag ``quad.motor_time_constant``); body ``rod`` with hinges ``hook_y``
        (β) and ``hook_x`` (α), site ``rod_end`` and the hook head of :func:`add_hook_head`.
    """
    quad = quad or Quadrotor()
    hook = hook or HookRod()
    head = head or HookHead()
    rotors = rotors or RotorLimits()
    contact = contact or Contact()

    spec = mujoco.MjSpec()
    spec.modelname = "quadrotor"
    spec.compiler.degree = False  # every angle here is in radians
    drone = spec.worldbody.add_body(name="body")
    drone.add_freejoint(name="free")
    drone.explicitinertial = True
    drone.mass = quad.mass
    drone.inertia = [quad.inertia_x, quad.inertia_y, quad.inertia_z]
    drone.add_site(name="com")
    visual = {"contype": 0, "conaffinity": 0, "mass": 0.0, "group": 1}
    drone.add_geom(  # the frame stands on the ground after landing (it has no mass: the
        name="frame",  # body's inertia is explicit)
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.04, 0.03, 0.015],
        rgba=[0.2, 0.2, 0.25, 1],
        contype=int(Collision.DRONE),
        conaffinity=int(Collision.TERRAIN),
        mass=0.0,
    )
    for name, pos in zip(ROTOR_NAMES, rotor_positions(quad), strict=True):
        drone.add_geom(
            name=f"arm_{name}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, *pos],
            size=[0.005, 0, 0],
            rgba=[0.3, 0.3, 0.3, 1],
            **visual,
        )
        drone.add_geom(
            name=f"prop_{name}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            pos=pos,
            size=[0.06, 0.003, 0],
            rgba=[0.6, 0.6, 0.9, 0.5],
            **visual,
        )
        drone.add_site(name=f"rotor_{name}", pos=pos)

    for name, sign in zip(ROTOR_NAMES, YAW_SIGNS, strict=True):
        act = spec.add_actuator(name=f"thrust_{name}")
        act.trntype = mujoco.mjtTrn.mjTRN_SITE
        act.target = f"rotor_{name}"
        act.gear = [0, 0, 1, 0, 0, sign * quad.yaw_torque_per_thrust]
        act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
        act.dynprm[0] = quad.motor_time_constant
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.gainprm[0] = 1.0
        act.biastype = mujoco.mjtBias.mjBIAS_NONE
        act.ctrllimited = True
        act.ctrlrange = [0.0, rotors.thrust_max]

    rod = drone.add_body(name="rod")
    for joint_name, axis in (("hook_y", [0, 1, 0]), ("hook_x", [1, 0, 0])):
        rod.add_joint(
            name=joint_name,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=axis,
            damping=hook.joint_damping,
        )
    L = hook.length
    rod.explicitinertial = True
    rod.mass = hook.hook_mass
    rod.ipos = [0, 0, -L]
    # A point mass; a small isotropic inertia keeps the body's inertia positive definite.
    rod.inertia = [1e-7, 1e-7, 1e-7]
    rod.add_geom(
        name="rod",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        fromto=[0, 0, 0, 0, 0, -L],
        size=[0.005, 0, 0],
        rgba=[0.1, 0.1, 0.1, 1],
        **visual,
    )
    rod.add_site(name="rod_end", pos=[0, 0, -L])
    add_hook_head(rod, head, contact, origin=(0.0, 0.0, -L))
    return spec


def hook_probe_part(head: HookHead | None = None, contact: Contact | None = None) -> mujoco.MjSpec:
    """A hook head alone, on three slide joints, to be driven along a prescribed path in tests.

    The body ``probe`` (1 kg, gravity-compensated) slides along the x, y and z axes of the
    frame it is attached at (joints ``probe_x``, ``probe_y``, ``probe_z``). The driver sets
    their positions **and velocities** every step, so the contact solver sees the hook's real
    velocity (a mocap body would look still to it, and its soft contact would let the thin
    parts pass through each other); the contact's push back on the probe is overwritten at
    the next step. Its frame is the hook frame (origin at the rod end); it carries the geoms
    and sites of :func:`add_hook_head`.
    """
    head = head or HookHead()
    contact = contact or Contact()
    spec = mujoco.MjSpec()
    spec.modelname = "hook_probe"
    spec.compiler.degree = False  # every angle here is in radians
    body = spec.worldbody.add_body(name="probe", gravcomp=1.0)
    body.explicitinertial = True
    body.mass = 1.0
    body.inertia = [1e-3, 1e-3, 1e-3]
    for name, axis in (("probe_x", [1, 0, 0]), ("probe_y", [0, 1, 0]), ("probe_z", [0, 0, 1])):
        body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis)
    add_hook_head(body, head, contact)
    return spec
