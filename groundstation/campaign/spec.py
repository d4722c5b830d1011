"""A campaign: many seeded lockstep missions over a grid or a random sample of mission fields
and faults, read from a versioned TOML file.

::

    format_version = 1
    name = "rough class"
    mission = "rough_terrain"      # a shipped mission's name or a mission file
    seed = 0                       # the k-th run of every grid point is seeded seed + k
    runs = 100                     # runs per grid point (a random sample when [sample] is set)

    [grid]                         # every combination; each key's value is a list
    "ugv.speed_m_s" = [0.3, 0.6, 1.0]

    [sample]                       # drawn per run from the run's seed
    "payload.mass_kg" = { uniform = [0.05, 0.2] }
    "ugv.payload_yaw_on_trailer_rad" = { uniform = [-3.14159, 3.14159] }
    "drone_start.position_m" = { uniform = [[-1.5, -1.5, 0.8], [1.5, 1.5, 1.5]] }
    "terrain.seed" = { integers = [0, 1000] }
    "faults.radio_loss" = { choice = [0.0, 0.05, 0.1] }

Keys name a mission file's fields (``section.field``, as in the mission file, checked by the
mission parser for every run) or a fault of the simulated hardware:

- ``faults.radio_loss`` (mean, bursty), ``faults.radio_latency_s`` [s],
  ``faults.radio_bit_errors`` (probability that a bit on the air flips);
- ``faults.mocap_dropout`` [start, duration] [s], or a list of them (``[]``: none);
- ``faults.radio_blackout`` [start, duration] [s], or a list of them: the radio silent
  both ways, counted from its first packet (the mission's start);
- ``faults.mocap_rate_hz`` (NatNet frames per second);
- ``truth.inertia_scale``, ``truth.friction_scale``: the world's drone inertia and rod-joint
  friction over the nominal values the planner and firmware believe (model mismatch);
  ``truth.ugv_speed_scale``: the world's UGV speed over the mission's, which the twin uses;
- ``station.guidance_window_s``: the station's terminal guidance [s] (0: none), for
  comparisons.

A sampled value is ``{ uniform = [lo, hi] }`` (numbers or equal-length vectors),
``{ integers = [lo, hi] }`` (inclusive) or ``{ choice = [...] }``.
"""

import itertools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.campaign.lockstep import LockstepRun
from groundstation.campaign.spans import spans_of
from groundstation.config.mission_file import (
    DEFAULT_MISSION,
    Mission,
    load_mission,
    mission_from_document,
    mission_source,
    mission_to_toml,
)
from groundstation.errors import ConfigError

FORMAT_VERSION = 1
FAULT_KEYS = (
    "radio_loss", "radio_latency_s", "radio_bit_errors", "radio_blackout",
    "mocap_dropout", "mocap_rate_hz",
)  # fmt: skip
SPAN_FAULTS = {"mocap_dropout": "mocap_dropouts", "radio_blackout": "radio_blackouts"}
"""Faults given as spans (:mod:`groundstation.campaign.spans`) → the LockstepRun field."""
TRUTH_KEYS = ("inertia_scale", "friction_scale", "ugv_speed_scale")
STATION_KEYS = ("guidance_window_s",)
SAMPLERS = ("uniform", "integers", "choice")


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: its mission, its lockstep run (seed, faults, model mismatch)
    and the campaign values that made them (the sampled ones were drawn from the seed)."""

    index: int
    mission: Mission
    run: LockstepRun
    values: dict[str, object] = field(default_factory=dict)
    """Campaign key → the value this run got (the varied ones only)."""

    @property
    def seed(self) -> int:
        return self.run.seed


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed campaign file (module docstring)."""

    name: str
    mission: Mission
    seed: int
    runs: int
    grid: dict[str, list]
    sample: dict[str, dict]

    def expand(self) -> list[RunSpec]:
        """Every run: each grid point × ``runs`` seeds, sampled values drawn per seed; every
        grid point flies the same seeds (so the same sampled missions: a paired comparison)."""
        keys = list(self.grid)
        points = list(itertools.product(*(self.grid[k] for k in keys))) or [()]
        document = _document(self.mission)
        specs = []
        for point in points:
            for k in range(self.runs):
                index = len(specs)
                seed = self.seed + k
                rng = np.random.default_rng(seed)
                values = dict(zip(keys, point, strict=True))
                values |= {key: _draw(key, how, rng) for key, how in self.sample.items()}
                specs.append(_run(index, seed, document, values))
        return specs


def _document(mission: Mission) -> dict:
    return tomllib.loads(mission_to_toml(mission))


def _run(index: int, seed: int, document: dict, values: dict[str, object]) -> RunSpec:
    document = {k: dict(v) if isinstance(v, dict) else v for k, v in document.items()}
    faults: dict[str, object] = {}
    for key, value in values.items():
        section, _, name = key.partition(".")
        if section == "faults" and name in SPAN_FAULTS:
            faults[SPAN_FAULTS[name]] = spans_of(key, value)
        elif section in ("faults", "truth", "station"):
            faults[name] = _number(key, value)
        else:
            document.setdefault(section, {})[name] = value
    if "path_points_m" in document.get("ugv", {}):
        document["ugv"]["path"] = "points"
    mission = mission_from_document(document)
    if "mocap_rate_hz" in faults:
        faults["natnet_rate_hz"] = faults.pop("mocap_rate_hz")
    return RunSpec(index, mission, LockstepRun(seed=seed, **faults), values)


def _number(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key}: expected a number, got {value!r}")
    return float(value)


def _draw(key: str, how: dict, rng: np.random.Generator) -> object:
    ((kind, argument),) = how.items()
    if kind == "choice":
        return argument[int(rng.integers(len(argument)))]
    lo, hi = argument
    if kind == "integers":
        return int(rng.integers(int(lo), int(hi) + 1))
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    drawn = np.asarray(rng.uniform(lo, hi))
    return float(drawn) if drawn.ndim == 0 else [float(v) for v in drawn]


def _check_key(key: str) -> None:
    section, dot, name = key.partition(".")
    if not dot or not name:
        raise ConfigError(f"{key!r}: expected section.field (e.g. 'ugv.speed_m_s')")
    if section == "faults" and name not in FAULT_KEYS:
        raise ConfigError(f"{key!r}: unknown fault; expected one of {', '.join(FAULT_KEYS)}")
    if section == "truth" and name not in TRUTH_KEYS:
        raise ConfigError(f"{key!r}: unknown mismatch; expected one of {', '.join(TRUTH_KEYS)}")
    if section == "station" and name not in STATION_KEYS:
        raise ConfigError(f"{key!r}: unknown station knob; expected {', '.join(STATION_KEYS)}")


def _check_sampler(key: str, how: object) -> None:
    if not isinstance(how, dict) or len(how) != 1 or next(iter(how)) not in SAMPLERS:
        raise ConfigError(
            f"sample {key!r}: expected one of {{ uniform = [lo, hi] }}, "
            f"{{ integers = [lo, hi] }}, {{ choice = [...] }}; got {how!r}"
        )
    ((kind, argument),) = how.items()
    if not isinstance(argument, list) or not argument:
        raise ConfigError(f"sample {key!r}: {kind} needs a non-empty list")
    if kind != "choice" and len(argument) != 2:
        raise ConfigError(f"sample {key!r}: {kind} needs [lo, hi], got {argument!r}")
    if kind == "uniform":
        try:
            lo, hi = (np.asarray(v, float) for v in argument)
        except (TypeError, ValueError):
            raise ConfigError(f"sample {key!r}: uniform bounds must be numbers") from None
        if lo.shape != hi.shape or not np.all(np.isfinite(lo) & np.isfinite(hi) & (lo <= hi)):
            raise ConfigError(f"sample {key!r}: expected lo ≤ hi of one shape, got {argument!r}")


def _mission_named(name: str, relative_to: Path | None) -> Mission:
    return load_mission(mission_source(name, relative_to))


def campaign_from_document(
    document: dict, source: str = "<campaign>", relative_to: Path | None = None
) -> CampaignSpec:
    """A :class:`CampaignSpec` from a parsed TOML document; :class:`ConfigError` naming the
    field on any fault, and every run's mission checked before anything flies."""
    known = {"format_version", "name", "mission", "seed", "runs", "grid", "sample"}
    unknown = sorted(set(document) - known)
    if unknown:
        raise ConfigError(
            f"{source}: unknown key(s) {', '.join(unknown)}; expected {sorted(known)}"
        )
    if document.get("format_version") != FORMAT_VERSION:
        raise ConfigError(f"{source}: format_version must be {FORMAT_VERSION}")
    seed, runs = document.get("seed", 0), document.get("runs", 1)
    for name, value, lo in (("seed", seed, 0), ("runs", runs, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            raise ConfigError(f"{source}: {name} must be an integer ≥ {lo}, got {value!r}")
    grid, sample = document.get("grid", {}), document.get("sample", {})
    if not isinstance(grid, dict) or not isinstance(sample, dict):
        raise ConfigError(f"{source}: [grid] and [sample] must be tables")
    for key, values in grid.items():
        _check_key(key)
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{source}: grid {key!r}: expected a non-empty list of values")
    for key, how in sample.items():
        _check_key(key)
        _check_sampler(key, how)
    both = set(grid) & set(sample)
    if both:
        raise ConfigError(f"{source}: {', '.join(sorted(both))} both in [grid] and [sample]")
    mission = _mission_named(str(document.get("mission", DEFAULT_MISSION)), relative_to)
    spec = CampaignSpec(str(document.get("name", "campaign")), mission, seed, runs, grid, sample)
    try:
        spec.expand()  # every run's mission through the mission parser, before any flies
    except ConfigError as error:
        raise ConfigError(f"{source}: {error}") from None
    return spec


def load_campaign(path: Path) -> CampaignSpec:
    """Read and check a campaign file (module docstring)."""
    try:
        document = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: campaign file not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: TOML syntax error: {error}") from None
    return campaign_from_document(document, str(path), Path(path).parent)


def seeds_campaign(mission: str, seeds: int, first_seed: int = 0) -> CampaignSpec:
    """``--mission NAME --seeds N``: the mission as it is, flown with N seeds of the noise
    (IMU, radio); sample ``terrain.seed`` in a file to vary the ground too."""
    document = {
        "format_version": FORMAT_VERSION,
        "name": f"{mission} × {seeds} seeds",
        "mission": mission,
        "seed": first_seed,
        "runs": seeds,
    }
    return campaign_from_document(document)


__all__ = [
    "CampaignSpec",
    "RunSpec",
    "campaign_from_document",
    "load_campaign",
    "seeds_campaign",
]
