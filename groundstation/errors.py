"""The ground station's error hierarchy.

Every error raised on purpose by ``groundstation`` derives from :class:`HookgraspError` and
from the builtin it refines, so callers may catch either. ``drivers`` and ``logs`` may not
import ``groundstation`` (see DESIGN.md), so their errors live in their own packages and
derive from the same builtins.
"""


class HookgraspError(Exception):
    """Base class of every error the ground station raises on purpose."""


class ConfigError(HookgraspError, ValueError):
    """A mission file or an option is malformed; the message names the field and the fault."""


class ShapeError(HookgraspError, ValueError):
    """An array given at a public edge has the wrong shape."""


class ModelDomainError(HookgraspError, ValueError):
    """A state lies outside the domain where the dynamics model is valid.

    The rod angles of eq. (2b) are singular when the rod is horizontal (cos α = 0) and the
    roll-pitch-yaw rates are singular at pitch ±90°; the model refuses states near either.
    """
