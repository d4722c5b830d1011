"""Input checks used at every public edge: one helper per kind of check."""

from collections.abc import Sequence

import numpy as np

from groundstation.errors import ShapeError


def as_array(name: str, value, shape: Sequence[int]) -> np.ndarray:
    """Return ``value`` as a float array of exactly ``shape``, or raise :class:`ShapeError`.

    The message says what was expected and what came, e.g. ``"xi: expected (16,), got (15,)"``.
    Non-finite entries are refused too, since NaN would propagate silently through the model.
    """
    array = np.asarray(value, dtype=float)
    if array.shape != tuple(shape):
        raise ShapeError(f"{name}: expected {tuple(shape)}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ShapeError(f"{name}: contains NaN or infinity")
    return array
