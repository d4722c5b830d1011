"""The safety monitor and the terrain-news format."""

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.errors import ConfigError
from groundstation.mission.news import (
    MAX_PART,
    NewsError,
    PartGrid,
    TerrainNews,
    decode_news,
    encode_news,
)
from groundstation.mission.safety import (
    SafetyAction,
    SafetyInputs,
    SafetyLimits,
    SafetyMonitor,
    assess,
)
from groundstation.twin.terrain import Terrain
from sim_bridge.terrain_news import part_message

LIMITS = SafetyLimits.for_arena((-2.5, -2.5, 0.05), (2.5, 2.5, 2.2))
HOVER = np.array([1.0, 1.0, 1.1])


def inputs(**changes) -> SafetyInputs:
    values = dict(now=10.0, flying=True, last_mocap=9.995, drone_position=HOVER)
    return SafetyInputs(**(values | changes))


def test_all_well_is_nominal():
    assert assess(LIMITS, inputs()).action is SafetyAction.NOMINAL


@pytest.mark.parametrize(
    "changes, action, words",
    [
        (dict(last_mocap=9.7), SafetyAction.HOLD, "mocap dropout"),
        (dict(last_mocap=9.4), SafetyAction.LAND, "mocap lost"),
        (dict(last_mocap=None), SafetyAction.LAND, "no drone pose"),
        (dict(link_lost=True), SafetyAction.LAND, "link lost"),
        (dict(link_connected=False), SafetyAction.LAND, "link closed"),
        (dict(tracking_error_m=0.8), SafetyAction.LAND, "tracking error"),
        (dict(drone_position=np.array([2.7, 0, 1])), SafetyAction.LAND, "geofence"),
        (dict(drone_position=np.array([3.5, 0, 1])), SafetyAction.EMERGENCY_STOP, "geofence"),
    ],
)
def test_each_check_gives_its_action_and_reason(changes, action, words):
    verdict = assess(LIMITS, inputs(**changes))
    assert verdict.action is action and words in verdict.reason


def test_on_the_ground_only_the_link_counts():
    grounded = inputs(flying=False, last_mocap=None, drone_position=np.array([9.0, 0, 0]))
    assert assess(LIMITS, grounded).action is SafetyAction.NOMINAL
    assert assess(LIMITS, inputs(flying=False, link_lost=True)).action is SafetyAction.LAND


def test_the_worst_verdict_wins():
    verdict = assess(LIMITS, inputs(last_mocap=9.7, drone_position=np.array([3.5, 0, 1])))
    assert verdict.action is SafetyAction.EMERGENCY_STOP


def test_the_monitor_reports_changes_clears_a_hold_and_latches_a_landing():
    monitor = SafetyMonitor(LIMITS)
    assert monitor.update(inputs()) is None
    assert monitor.update(inputs(last_mocap=9.7)).action is SafetyAction.HOLD
    assert monitor.update(inputs(last_mocap=9.65)) is None  # still holding
    assert monitor.update(inputs()).action is SafetyAction.NOMINAL
    assert monitor.update(inputs(last_mocap=9.0)).action is SafetyAction.LAND
    assert monitor.update(inputs()) is None  # latched
    assert monitor.update(inputs(last_mocap=9.7)) is None
    stop = monitor.update(inputs(drone_position=np.array([3.5, 0, 1])))
    assert stop.action is SafetyAction.EMERGENCY_STOP


def test_limits_are_validated():
    with pytest.raises(ConfigError, match="mocap"):
        SafetyLimits(mocap_hold_s=1.0, mocap_land_s=0.5)
    with pytest.raises(ConfigError, match="geofence"):
        SafetyLimits(geofence_min_m=(0, 0, 0), geofence_max_m=(1, -1, 1))
    with pytest.raises(ConfigError, match="max_tracking_error_m"):
        SafetyLimits(max_tracking_error_m=0)


@given(st.integers(0, MAX_PART), st.floats(0, 1e6, allow_nan=False))
def test_news_round_trips(part, time_s):
    news = TerrainNews(part, time_s)
    assert decode_news(encode_news(news)) == news


@given(st.binary(max_size=600))
def test_any_bytes_give_news_or_a_news_error(data):
    try:
        news = decode_news(data)
    except NewsError:
        return
    assert isinstance(news, TerrainNews)


def test_the_world_news_servers_datagrams_are_understood():
    terrain = Terrain(seed=3)
    news = decode_news(part_message(terrain, 4, 2.5))
    assert news == TerrainNews(4, 2.5)


def test_the_news_server_writes_with_the_station_encoder():
    terrain = Terrain(seed=3)
    data = part_message(terrain, 4, 1 / 3)
    message = json.loads(data)
    nodes = [tuple(node) for node in message["nodes"]]
    grid = PartGrid(message["spacing"], tuple(message["half_extent"]), nodes)
    assert nodes and data == encode_news(TerrainNews(4, 1 / 3), grid)
    assert decode_news(data).time_s == 1 / 3  # the reveal time arrives as the world had it


def test_a_grid_round_trips_with_heights_to_ten_micrometres():
    grid = PartGrid(0.25, (1.5, 2.25), [(0, 1, 0.123456789), (2, 3, -0.5)])
    data = encode_news(TerrainNews(7, 4.2), grid)
    assert decode_news(data) == TerrainNews(7, 4.2)
    assert json.loads(data)["nodes"] == [[0, 1, 0.12346], [2, 3, -0.5]]


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_the_encoder_refuses_a_grid_number_json_cannot_hold(bad):
    for grid in (
        PartGrid(0.25, (1.5, 2.25), [(0, 0, bad)]),
        PartGrid(bad, (1.5, 2.25), []),
    ):
        with pytest.raises(NewsError, match="part 1"):
            encode_news(TerrainNews(1, 2.0), grid)


@pytest.mark.parametrize(
    "data",
    [
        b'{"type": "terrain", "part": -1, "time": 0}',
        b'{"type": "terrain", "part": true, "time": 0}',
        b'{"type": "terrain", "part": 1, "time": NaN}',
        b'{"type": "terrain", "part": 1}',
        b'{"type": "terrain", "part": 1, "time": 2, "nodes": [[1, 2]]}',
        b'{"type": "wind", "part": 1, "time": 2}',
        b"[1, 2]",
        b"\xff\xfe",
    ],
)
def test_malformed_news_is_refused(data):
    with pytest.raises(NewsError):
        decode_news(data)
