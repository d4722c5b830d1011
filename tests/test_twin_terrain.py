"""Tests of the rough terrain height field and its reveal at run time (twin.terrain)."""

import mujoco
import numpy as np
import pytest

from groundstation.errors import ConfigError
from groundstation.twin.bodies import Collision, TerrainSpec
from groundstation.twin.terrain import Terrain


def _scene(terrain: Terrain, ball_at=None):
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    terrain.add_to(spec)
    if ball_at is not None:
        ball = spec.worldbody.add_body(name="ball", pos=list(ball_at))
        ball.add_freejoint()
        ball.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.03, 0, 0],
            mass=0.1,
            contype=int(Collision.PAYLOAD),
            conaffinity=int(Collision.TERRAIN),
            group=3,
        )
    model = spec.compile()
    terrain.apply(model)
    return model, mujoco.MjData(model)


def _surface(model, data, x, y):
    """Height of the terrain geom under (x, y) by a downward ray [m]."""
    mujoco.mj_forward(model, data)
    geomid = np.zeros(1, dtype=np.int32)
    groups = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # terrain only, not the ball
    dist = mujoco.mj_ray(
        model, data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]), groups, 1, -1, geomid
    )
    assert geomid[0] == model.geom("terrain").id
    return 1.0 - dist


def test_grid_and_parts():
    """Nodes on a 0.25 m grid, heights in [0, 0.12] m, six parts that partition the nodes."""
    terrain = Terrain(seed=3)
    spec = terrain.spec
    heights = terrain.node_heights(revealed_only=False)
    assert heights.shape == spec.nodes == (19, 13)
    assert heights.min() >= 0 and heights.max() <= 0.12
    assert heights.max() > 0.1 and heights.min() < 0.02  # really uses the range
    assert terrain.n_parts == 6
    np.testing.assert_array_equal(terrain.node_heights(), 0.0)
    owners = [
        terrain.part_at(x, y)
        for x in np.arange(-1.5, 1.51, 0.25)
        for y in np.arange(-2.25, 2.26, 0.25)
    ]
    assert set(owners) == set(range(6))
    for k in range(6):
        terrain.reveal(k)
        assert len(terrain.revealed) == k + 1
    np.testing.assert_array_equal(terrain.node_heights(), heights)
    assert np.all(Terrain(seed=None).node_heights(revealed_only=False) == 0)


def test_revealed_heights_are_the_geometry():
    """A ray finds 0 m before a part is revealed and the node height after, facets flat."""
    terrain = Terrain(seed=1)
    model, data = _scene(terrain)
    part = terrain.part_at(0.5, 0.5)
    i, j = round((0.5 + 2.25) / 0.25), round((0.5 + 1.5) / 0.25)
    assert _surface(model, data, 0.5, 0.5) == pytest.approx(0.0, abs=1e-9)
    terrain.reveal(part, model)
    h = terrain.node_heights()
    assert _surface(model, data, 0.5, 0.5) == pytest.approx(h[i, j], abs=1e-6)
    # Along a grid line the facets are flat: the midpoint is the mean of its two nodes.
    mid = _surface(model, data, 0.625, 0.5)
    assert mid == pytest.approx((h[i, j] + h[i, j + 1]) / 2, abs=1e-6)


def test_reveal_at_run_time_moves_contact():
    """A ball already falling when its part appears comes to rest on the revealed node."""
    terrain = Terrain(seed=5)
    x, y = 0.5, -1.0
    i, j = round((y + 2.25) / 0.25), round((x + 1.5) / 0.25)
    model, data = _scene(terrain, ball_at=(x, y, 0.4))
    for _ in range(50):  # 0.1 s of free fall on the default 2 ms step: no contact yet
        mujoco.mj_step(model, data)
    assert data.ncon == 0
    terrain.reveal(terrain.part_at(x, y), model)
    target = terrain.node_heights()[i, j]
    assert target > 0.05
    for _ in range(1500):
        mujoco.mj_step(model, data)
    pos = data.body("ball").xpos
    surface = _surface(model, data, pos[0], pos[1])
    assert surface > 0.03  # it rests on the revealed relief, not on the old flat ground
    assert pos[2] == pytest.approx(surface + 0.03, abs=0.01)


def test_parts_under_a_point():
    """A point inside a cell is under the parts of the cell's four corners."""
    terrain = Terrain(seed=0)
    assert terrain.parts_under(0.8, 1.0) == {terrain.part_at(0.8, 1.0)}
    boundary = terrain.parts_under(0.1, 0.85)  # cell between parts on both axes
    assert len(boundary) == 4


def test_parts_under_a_footprint():
    """With a margin (a wheel's radius) the cells the square (x, y) ± margin meets count too."""
    terrain = Terrain(seed=0)
    inner = terrain.part_at(0.8, 1.1)  # cell x in [0.75, 1], y in [1, 1.25], one part
    assert terrain.parts_under(0.8, 1.1, margin=0.05) == {inner}
    reach = terrain.parts_under(0.8, 1.1, margin=0.15)  # reaches the cell below y = 1
    assert reach == {inner, terrain.part_at(0.8, 0.5)}
    assert terrain.parts_under(1.45, 2.2, margin=0.2) == {terrain.part_at(1.5, 2.25)}  # edge


def test_bad_terrain_inputs():
    with pytest.raises(ConfigError):
        TerrainSpec(half_extent=(1.3, 2.0))
    with pytest.raises(ConfigError):
        Terrain(seed=0).reveal(6)
    with pytest.raises(ConfigError):
        TerrainSpec(spacing=-0.25)
