"""The ground vehicle with its trailer, and the payload, as ``mujoco.MjSpec`` parts.

Car (lab §4): chassis on a free joint, front wheels on steering hinges (Ackermann split done
by the controller, :func:`ackermann`), four driven wheels. The drive model of lab §4.2,
τ = C_m1·d − C_m2·v − C_m3·sign(v) on every wheel, is built from MuJoCo elements so that it
runs inside the physics step: a fixed tendon ``drive`` over the four wheel hinges with
coefficients r/4 (its velocity is the mean rim speed v), an actuator ``throttle`` on it with
gain 4·C_m1/r and velocity bias −4·C_m2/r (each wheel then sees C_m1·d − C_m2·v), and the
Coulomb term as the tendon's friction loss 4·C_m3/r. The control of ``throttle`` is the duty d.

Trailer (lab §5): hitch on the car → ball joint ``hitch`` → drawbar → pitch hinge
``dolly_pitch`` → dolly with the front axle → yaw hinge ``turntable`` → rear frame with the
rear axle and the top plate. The turntable is what makes it dolly-steered.

Payload (lab §3): a box shell with its mass in a small cube near the bottom and a ring of
capsules on a post on top; the ring stands in the payload's y-z plane.

Part frames: the car part's origin is the chassis origin at axle height; place it at
z = wheel radius above flat ground. The payload part's origin is the middle of its bottom face.
"""

from __future__ import annotations

import mujoco
import numpy as np

from groundstation.twin.bodies import Car, Collision, Contact, Payload, Trailer

_VISUAL = {"contype": 0, "conaffinity": 0, "group": 1}


def _inertial(body: mujoco.MjsBody, mass: float, inertia, ipos=(0.0, 0.0, 0.0)) -> None:
    body.explicitinertial = True
    body.mass = mass
    body.inertia = list(inertia)
    body.ipos = list(ipos)


def _cylinder_inertia(mass: float, radius: float, width: float) -> list[float]:
    """Principal inertia of a solid cylinder whose axis is body y [kg m²]."""
    side = mass * (3 * radius**2 + width**2) / 12
    return [side, mass * radius**2 / 2, side]


def _add_wheel(
    parent: mujoco.MjsBody,
    name: str,
    pos,
    radius: float,
    width: float,
    mass: float,
    contact: Contact,
    joint: dict,
) -> mujoco.MjsBody:
    wheel = parent.add_body(name=f"wheel_{name}", pos=list(pos))
    _inertial(wheel, mass, _cylinder_inertia(mass, radius, width))
    wheel.add_joint(name=f"spin_{name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], **joint)
    wheel.add_geom(
        name=f"tyre_{name}",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        fromto=[0, -width / 2, 0, 0, width / 2, 0],
        size=[radius, 0, 0],
        contype=int(Collision.WHEEL),
        conaffinity=int(Collision.TERRAIN),
        condim=6,
        friction=contact.tyre_friction,
        solimp=contact.solimp,
        rgba=[0.1, 0.1, 0.1, 1],
    )
    return wheel


def ackermann(steer: float, car: Car) -> tuple[float, float]:
    """Left and right front-wheel angles [rad] for a bicycle-model steering angle [rad].

    Both wheels turn about the instantaneous centre of the rear axle line:
    tan δ_l,r = W / (W / tan δ ∓ T/2), with W the wheelbase and T the steering track
    (lab §16 pitfall 15: do not swap them).
    """
    if abs(steer) < 1e-9:
        return 0.0, 0.0
    W, T = car.wheelbase, car.steering_track
    radius = W / np.tan(steer)
    return float(np.arctan(W / (radius - T / 2))), float(np.arctan(W / (radius + T / 2)))


def car_part(
    car: Car | None = None, trailer: Trailer | None = None, contact: Contact | None = None
) -> mujoco.MjSpec:
    """Build the F1Tenth car towing the dolly-steered trailer.

    Returns
    -------
    mujoco.MjSpec
        Named elements: body ``chassis`` (free joint ``free``, site ``chassis``), steering
        hinges ``steer_fl``/``steer_fr`` with position actuators ``steer_left``/``steer_right``
        [rad], wheel hinges ``spin_fl``, ``spin_fr``, ``spin_rl``, ``spin_rr``, tendon
        ``drive`` with actuator ``throttle`` (control = duty d); trailer bodies ``drawbar``,
        ``dolly``, ``trailer`` with joints ``hitch`` (ball), ``dolly_pitch``, ``turntable``,
        geom ``plate`` and site ``payload_seat`` (the middle of the plate's top where the
        payload stands).
    """
    car = car or Car()
    trailer = trailer or Trailer()
    contact = contact or Contact()
    spec = mujoco.MjSpec()
    spec.modelname = "ugv"
    spec.compiler.degree = False  # every angle here is in radians
    chassis = spec.worldbody.add_body(name="chassis")
    chassis.add_freejoint(name="free")
    _inertial(chassis, car.chassis_mass, car.chassis_inertia)
    chassis.add_site(name="chassis")
    chassis.add_geom(
        name="body",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0, 0, 0.03],
        size=[0.22, 0.09, 0.03],
        mass=0.0,
        rgba=[0.8, 0.1, 0.1, 1],
        **_VISUAL,
    )

    wheel_joint = {
        "armature": car.wheel_armature,
        "damping": car.wheel_damping,
    }
    r, w = car.wheel_radius, car.wheel_width
    for side, sy in (("l", 1.0), ("r", -1.0)):
        knuckle_pos = [car.wheel_x, sy * car.steer_y, 0]
        steer_body = chassis.add_body(name=f"knuckle_f{side}", pos=knuckle_pos)
        k = car.knuckle_mass
        _inertial(steer_body, k, [k * 0.01**2] * 3)
        steer_body.add_joint(
            name=f"steer_f{side}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 0, 1],
            range=[-car.steer_range, car.steer_range],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            frictionloss=car.steer_frictionloss,
            damping=car.steer_damping,
            armature=car.steer_armature,
        )
        offset = [0, sy * (car.wheel_y - car.steer_y), 0]
        _add_wheel(steer_body, f"f{side}", offset, r, w, car.wheel_mass, contact, wheel_joint)
        _add_wheel(
            chassis,
            f"r{side}",
            [-car.wheel_x, sy * car.wheel_y, 0],
            r,
            w,
            car.wheel_mass,
            contact,
            wheel_joint,
        )
        act = spec.add_actuator(name="steer_left" if sy > 0 else "steer_right")
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.target = f"steer_f{side}"
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.gainprm[0] = car.steer_kp
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.biasprm[1] = -car.steer_kp
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-car.steer_range, car.steer_range]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-car.steer_force_max, car.steer_force_max]

    drive = car.drive
    tendon = spec.add_tendon(name="drive")
    for name in ("fl", "fr", "rl", "rr"):
        tendon.wrap_joint(f"spin_{name}", r / 4)
    tendon.frictionloss = 4 * drive.c_m3 / r
    act = spec.add_actuator(name="throttle")
    act.trntype = mujoco.mjtTrn.mjTRN_TENDON
    act.target = "drive"
    act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    act.gainprm[0] = 4 * drive.c_m1 / r
    act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    act.biasprm[2] = -4 * drive.c_m2 / r
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.ctrlrange = [-1.0, 1.0]
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-4 * drive.torque_max / r, 4 * drive.torque_max / r]

    _add_trailer(chassis, car, trailer, contact)
    return spec


def _add_trailer(chassis: mujoco.MjsBody, car: Car, trailer: Trailer, contact: Contact) -> None:
    """Drawbar, dolly and rear frame under ``chassis`` (lab §5).

    Lab §5 gives masses only; the inertias are those of simple shapes: the drawbar a slender
    rod, the dolly a bar across the track, the rear frame a box of the plate's footprint and
    0.1 m height, each with a small floor on the axes where the shape has none."""
    rt = trailer.wheel_radius
    hitch_z = rt - car.wheel_radius  # drawbar level when both stand on flat ground
    drawbar = chassis.add_body(name="drawbar", pos=[-car.hitch_x, 0, hitch_z])
    length = trailer.drawbar_length
    m = trailer.drawbar_mass
    _inertial(drawbar, m, [1e-5, m * length**2 / 12, m * length**2 / 12], [-length / 2, 0, 0])
    drawbar.add_joint(name="hitch", type=mujoco.mjtJoint.mjJNT_BALL, damping=trailer.hitch_damping)
    drawbar.add_geom(
        name="drawbar",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0, 0, 0, -length, 0, 0],
        size=[0.006, 0, 0],
        mass=0.0,
        rgba=[0.4, 0.4, 0.4, 1],
        **_VISUAL,
    )
    dolly = drawbar.add_body(name="dolly", pos=[-length, 0, 0])
    m = trailer.front_mass
    _inertial(dolly, m, [m * trailer.track**2 / 12, 1e-4, m * trailer.track**2 / 12])
    dolly.add_joint(name="dolly_pitch", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
    rear = dolly.add_body(name="trailer")
    hx, hy, hz = trailer.plate_half_size
    plate_z = trailer.plate_top_height - rt - hz
    m = trailer.rear_mass
    _inertial(
        rear,
        m,
        [m * (hy**2 + 0.05**2) / 3, m * (hx**2 + 0.05**2) / 3, m * (hx**2 + hy**2) / 3],
        [trailer.plate_x, 0, plate_z / 2],
    )
    rear.add_joint(
        name="turntable",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0, 0, 1],
        damping=trailer.turntable_damping,
    )
    rear.add_geom(
        name="plate",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[trailer.plate_x, 0, plate_z],
        size=[hx, hy, hz],
        contype=int(Collision.PLATE),
        conaffinity=int(Collision.PAYLOAD),
        condim=3,
        friction=contact.payload_friction,
        solref=contact.payload_solref,
        solimp=contact.solimp,
        mass=0.0,
        rgba=[0.6, 0.6, 0.65, 1],
    )
    rear.add_site(name="payload_seat", pos=[trailer.payload_x, 0, plate_z + hz])
    joint = {
        "armature": trailer.wheel_armature,
        "damping": trailer.wheel_damping,
        "frictionloss": trailer.wheel_frictionloss,
    }
    half_track = trailer.track / 2
    width = trailer.wheel_width
    for side, sy in (("l", 1.0), ("r", -1.0)):
        for body, axle, x in ((dolly, "f", 0.0), (rear, "r", -trailer.axle_distance)):
            _add_wheel(
                body,
                f"t{axle}{side}",
                [x, sy * half_track, 0],
                rt,
                width,
                trailer.wheel_mass,
                contact,
                joint,
            )


def payload_part(payload: Payload | None = None, contact: Contact | None = None) -> mujoco.MjSpec:
    """Build the payload with its loop (lab §3).

    Returns
    -------
    mujoco.MjSpec
        Named elements: body ``body`` with free joint ``free``; geom ``shell``; geoms
        ``post`` and ``ring_<k>``; sites ``bottom`` (middle of the bottom face, the body
        origin) and ``ring_centre`` (the point the hook must hit, lab §3.3).
    """
    payload = payload or Payload()
    contact = contact or Contact()
    spec = mujoco.MjSpec()
    spec.modelname = "payload"
    spec.compiler.degree = False  # every angle here is in radians
    body = spec.worldbody.add_body(name="body")
    body.add_freejoint(name="free")
    n = payload.ring_segments
    total = payload.mass + (n + 2) * payload.part_mass
    a = payload.mass_box_half_size
    _inertial(body, total, [total * (2 * a) ** 2 / 6] * 3, [0, 0, payload.mass_box_height])
    hx, hy, hz = payload.box_half_size
    body.add_geom(
        name="shell",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0, 0, hz],
        size=[hx, hy, hz],
        contype=int(Collision.PAYLOAD),
        conaffinity=int(Collision.PLATE | Collision.HOOK | Collision.TERRAIN),
        condim=3,
        friction=contact.payload_friction,
        solref=contact.payload_solref,
        solimp=contact.solimp,
        mass=0.0,
        rgba=[0.2, 0.5, 0.9, 1],
    )
    ring = {
        "type": mujoco.mjtGeom.mjGEOM_CAPSULE,
        "contype": int(Collision.PAYLOAD),
        "conaffinity": int(Collision.HOOK),
        "condim": 3,
        "friction": contact.hook_friction,
        "solref": contact.hook_solref,
        "solimp": contact.solimp,
        "mass": 0.0,
        "rgba": [0.95, 0.95, 0.2, 1],
    }
    top = 2 * hz
    post_top = top + 2 * payload.post_half_length
    body.add_geom(
        name="post", fromto=[0, 0, top, 0, 0, post_top], size=[payload.post_radius, 0, 0], **ring
    )
    zc, R = payload.ring_centre_height, payload.ring_radius
    # Ring points start at the bottom (on the post) and go round in the y-z plane.
    phi = -np.pi / 2 + 2 * np.pi * np.arange(n + 1) / n
    pts = np.column_stack([np.zeros(n + 1), R * np.cos(phi), zc + R * np.sin(phi)])
    for k in range(n):
        body.add_geom(
            name=f"ring_{k}",
            fromto=np.concatenate([pts[k], pts[k + 1]]),
            size=[payload.ring_tube_radius, 0, 0],
            **ring,
        )
    body.add_site(name="bottom")
    body.add_site(name="ring_centre", pos=[0, 0, zc])
    return spec
