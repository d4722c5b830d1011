"""Physical parameters of the twin's scene parts, one frozen dataclass per physical thing.

The drone, hook rod and hook head come from :mod:`groundstation.model.params`, the rotors'
limits from :mod:`groundstation.model.rotors`; this module holds what only the MuJoCo world
needs: the payload, the F1Tenth car and its drive, the trailer, the terrain and the contact
parameters. Values come
from the lab hardware notes (docs/sources.md; "lab §N") or the paper; where we chose a value
ourselves the field says so.

Frames: every part's own frame is x forward, y left, z up; lengths in metres.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, fields

from groundstation.errors import ConfigError


class Collision(enum.IntFlag):
    """Collision bits of the world's geoms (MuJoCo contype/conaffinity).

    Two geoms touch when the contype of one shares a bit with the conaffinity of the other.
    Each part's geom has contype = its own bit and conaffinity = the bits it touches:
    wheels, payload and the drone's frame touch the terrain, the payload touches the trailer
    plate and the hook head; everything else is visual only."""

    TERRAIN = 1
    WHEEL = 2
    PLATE = 4
    PAYLOAD = 8
    HOOK = 16
    DRONE = 32


def _require_positive(obj, signed: tuple[str, ...] = ()) -> None:
    """Raise :class:`ConfigError` for any float field of ``obj`` (except ``signed``) not > 0."""
    for f in fields(obj):
        if f.name in signed:
            continue
        value = getattr(obj, f.name)
        if isinstance(value, float) and not value > 0:
            raise ConfigError(f"{type(obj).__name__}.{f.name} must be positive, got {value!r}")


@dataclass(frozen=True)
class Payload:
    """The payload: a box body with its mass low and a loop on top (lab §3)."""

    mass: float = 0.1
    """Mass m_load [kg] (paper Sec. VI; lab §3.1 lists 0.01–0.1 across contexts)."""
    box_half_size: tuple[float, float, float] = (0.08, 0.055, 0.045)
    """Half-sizes of the body shell [m] (lab §3.1, box variant 0.16 × 0.11 × 0.09)."""
    mass_box_half_size: float = 0.016
    """Half-size of the hidden cube that carries the mass [m] (lab §3.1)."""
    mass_box_height: float = 0.0175
    """Height of that cube's centre above the payload's bottom [m] (lab §3.1)."""
    post_half_length: float = 0.027
    """Half-length of the vertical post from the box top to the ring [m] (lab §3.2)."""
    post_radius: float = 0.002
    """Radius of the post [m] (lab §3.2)."""
    ring_radius: float = 0.026
    """Radius of the loop's centre line [m] (lab §3.2)."""
    ring_tube_radius: float = 0.004
    """Radius of the capsules that make the ring [m] (lab §3.2)."""
    ring_segments: int = 10
    """Number of capsules in the ring (lab §3.2 uses seven of unequal length)."""
    part_mass: float = 1e-4
    """Mass of each loop capsule [kg] (lab §3.2); the shell's too, our choice (lab §3.1: 1e-7)."""

    def __post_init__(self) -> None:
        _require_positive(self)
        if len(self.box_half_size) != 3 or min(self.box_half_size) <= 0:
            raise ConfigError(f"Payload.box_half_size: 3 positive values, got {self.box_half_size}")
        if self.ring_segments < 6:
            raise ConfigError(f"Payload.ring_segments must be >= 6, got {self.ring_segments}")

    @property
    def ring_centre_height(self) -> float:
        """Height of the ring centre above the payload's bottom [m] (the point to hit, lab §3.3).

        The ring stands in the payload's y-z plane, so its axis is the payload x axis."""
        return 2 * self.box_half_size[2] + 2 * self.post_half_length + self.ring_radius


@dataclass(frozen=True)
class CarDrive:
    """Wheel-torque drive model of the F1Tenth car (lab §4.2, sim column).

    Each wheel gets τ = C_m1·d − C_m2·v − C_m3·sign(v) [N m], |C_m1·d − C_m2·v| ≤ torque_max,
    with d the duty and v the mean wheel rim speed (≈ the car's longitudinal speed)."""

    c_m1: float = 52.4282
    """Duty gain C_m1 [N m per unit duty]."""
    c_m2: float = 5.2465
    """Speed damping C_m2 [N m s/m]."""
    c_m3: float = 1.119465
    """Coulomb drag C_m3 [N m] (the trailer's extra drag is in :class:`Trailer`)."""
    torque_max: float = 2.0
    """Clamp of each wheel's motor torque [N m] (lab §4.2)."""

    def __post_init__(self) -> None:
        _require_positive(self)


@dataclass(frozen=True)
class Car:
    """The F1Tenth car (lab §4.1, sim column)."""

    chassis_mass: float = 3.0
    """Chassis mass [kg]."""
    chassis_inertia: tuple[float, float, float] = (0.05, 0.05, 0.08)
    """Chassis principal inertia [kg m², body frame]."""
    wheel_mass: float = 0.1
    """Mass of each wheel [kg]."""
    wheel_radius: float = 0.052388
    """Wheel radius [m]."""
    wheel_width: float = 0.022225
    """Wheel width [m]."""
    wheel_x: float = 0.16113
    """Body-x distance of each axle from the chassis origin [m] (wheelbase 2·wheel_x)."""
    wheel_y: float = 0.122385
    """Body-y distance of each wheel centre [m]."""
    steer_y: float = 0.10016
    """Body-y distance of each steering hinge [m] (steering track 2·steer_y)."""
    steer_range: float = 0.6
    """Steering hinge range ± [rad]."""
    steer_kp: float = 15.0
    """Steering servo stiffness [N m/rad]."""
    steer_force_max: float = 5.0
    """Steering servo torque limit [N m]."""
    steer_frictionloss: float = 0.2
    """Steering joint Coulomb friction [N m]."""
    steer_damping: float = 0.2
    """Steering joint damping [N m s/rad]."""
    steer_armature: float = 0.001
    """Steering joint armature [kg m²]."""
    knuckle_mass: float = 0.01
    """Mass of each steering knuckle, the body between steering hinge and wheel [kg] (ours;
    MuJoCo needs a mass on every moving body)."""
    wheel_armature: float = 0.05
    """Wheel joint armature [kg m²] (lab §4.1). Large: with it the drive's 2 N m per wheel
    accelerates the car at about 1–2 m/s², as if the motor's rotor were geared to the wheels."""
    wheel_damping: float = 1e-5
    """Wheel joint damping [N m s/rad]."""
    hitch_x: float = 0.245
    """Distance of the trailer hitch behind the chassis origin [m] (lab §5)."""
    drive: CarDrive = field(default_factory=CarDrive)

    def __post_init__(self) -> None:
        _require_positive(self)
        if self.steer_y >= self.wheel_y:
            raise ConfigError("Car.steer_y must be inboard of Car.wheel_y")

    @property
    def wheelbase(self) -> float:
        """Distance between the axles [m]."""
        return 2 * self.wheel_x

    @property
    def steering_track(self) -> float:
        """Distance between the steering hinges [m] (Ackermann track, lab §16 pitfall 15)."""
        return 2 * self.steer_y


@dataclass(frozen=True)
class Trailer:
    """The dolly-steered two-axle trailer (lab §5)."""

    drawbar_length: float = 0.18
    """Hitch to front axle [m]."""
    axle_distance: float = 0.225
    """Front axle (turntable) to rear axle [m]."""
    track: float = 0.193
    """Distance between the wheels of one axle [m]."""
    wheel_radius: float = 0.0315
    """Trailer wheel radius [m]."""
    wheel_mass: float = 0.05
    """Mass of each trailer wheel [kg] (not listed in lab §5; our estimate)."""
    wheel_width: float = 0.02
    """Width of each trailer wheel [m] (not listed in lab §5; our estimate)."""
    hitch_damping: float = 1e-4
    """Damping of the hitch's ball joint [N m s/rad] (ours; lab §5 lists none)."""
    turntable_damping: float = 1e-3
    """Damping of the dolly's yaw hinge [N m s/rad] (ours; lab §5 lists none)."""
    drawbar_mass: float = 0.1
    """Drawbar mass [kg]."""
    front_mass: float = 0.3
    """Front axle (dolly) mass [kg]."""
    rear_mass: float = 0.3 + 1.5 + 1.11
    """Rear frame mass: rear axle 0.3, top plate 1.5 and bottom plate 1.11 [kg]."""
    plate_half_size: tuple[float, float, float] = (0.25, 0.1475, 0.003)
    """Half-sizes of the top plate [m]."""
    plate_x: float = -0.21
    """Body-x position of the plate centre on the rear frame (origin at the turntable) [m]."""
    plate_top_height: float = 0.119
    """Height of the plate's top surface above flat ground [m] (the predictor's value)."""
    payload_x: float = -0.1
    """Body-x position of the payload seat on the rear frame [m]: the x of lab §5's
    ``_trailer_middle``, a site on the front structure there (the rear frame is our choice)."""
    wheel_frictionloss: float = 0.0046
    """Coulomb friction of each trailer wheel joint [N m].

    The real car's parameter file (lab §4.2) raises C_m3 from 1.12 to 1.7 with the trailer:
    0.58 N more drag in its force model, which over four wheels of radius 0.0315 m is
    0.58·0.0315/4 ≈ 0.0046 N m per wheel (lab §5 lists 0.001 for the sim's joints)."""
    wheel_damping: float = 1e-5
    """Trailer wheel joint damping [N m s/rad]."""
    wheel_armature: float = 5e-5
    """Trailer wheel joint armature [kg m²]."""

    def __post_init__(self) -> None:
        _require_positive(self, signed=("plate_x", "payload_x"))


@dataclass(frozen=True)
class TerrainSpec:
    """Rough terrain as in the paper (Sec. VI): random node heights on a uniform grid."""

    spacing: float = 0.25
    """Grid spacing [m]."""
    height_max: float = 0.12
    """Node heights are uniform in [0, height_max] [m]."""
    half_extent: tuple[float, float] = (1.5, 2.25)
    """Half-sizes of the covered area in x and y [m], multiples of ``spacing``."""
    parts_x: int = 2
    """Number of parts along x."""
    parts_y: int = 3
    """Number of parts along y (six parts with the defaults, as in the paper)."""
    base_thickness: float = 0.05
    """Thickness of the height field's solid base below z = 0 [m]."""

    def __post_init__(self) -> None:
        _require_positive(self)
        for h in self.half_extent:
            n = 2 * h / self.spacing
            if abs(n - round(n)) > 1e-9 or h <= 0:
                raise ConfigError(
                    f"TerrainSpec.half_extent {self.half_extent} must be positive multiples of "
                    f"spacing/2 = {self.spacing / 2}"
                )
        if self.parts_x < 1 or self.parts_y < 1:
            raise ConfigError("TerrainSpec.parts_x and parts_y must be >= 1")

    @property
    def nodes(self) -> tuple[int, int]:
        """Number of grid nodes (rows along y, columns along x)."""
        return (
            round(2 * self.half_extent[1] / self.spacing) + 1,
            round(2 * self.half_extent[0] / self.spacing) + 1,
        )


@dataclass(frozen=True)
class Contact:
    """Contact parameters of the world (our choices; lab §3.4 and §16 pitfall 18).

    MuJoCo's soft contact: solref = (time constant [s], damping ratio), solimp the impedance
    curve; friction = (sliding, torsional [m], rolling [m])."""

    tyre_friction: tuple[float, float, float] = (2.5, 0.009, 0.0001)
    """Tyre–ground friction (lab §4.1), condim 6."""
    ground_friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    """Ground friction (MuJoCo default; the tyres' larger values win by max-mixing)."""
    payload_friction: tuple[float, float, float] = (0.8, 0.005, 0.0001)
    """Payload shell on the trailer plate [-] (our choice; PLA on aluminium ≈ 0.4–0.8)."""
    payload_solref: tuple[float, float] = (0.005, 1.0)
    """Payload shell and trailer plate solref. With MuJoCo's default 0.02 s the box rocks on
    its soft corner contacts and walks about 4 cm per lap of the paperclip at 1 m/s; at
    0.005 s it creeps five times less (hard plastic on aluminium is stiff)."""
    hook_friction: tuple[float, float, float] = (0.5, 0.005, 0.0001)
    """Hook head and loop [-] (our choice)."""
    hook_solref: tuple[float, float] = (0.004, 1.0)
    """Hook–loop solref: stiffer than MuJoCo's default 0.02 s so that the thin parts
    (3 and 4 mm radius) do not pass through each other at 1.3 m/s."""
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    """Impedance curve for every contact (MuJoCo's default)."""

    def __post_init__(self) -> None:
        if not self.hook_solref[0] > 0 or not self.payload_solref[0] > 0:
            raise ConfigError(
                f"Contact solref time constants must be > 0: {self.hook_solref}, "
                f"{self.payload_solref}"
            )
