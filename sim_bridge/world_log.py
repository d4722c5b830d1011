"""The simulated world's own log: what it knows and the station cannot, beside the flight log.

The station logs what it measured; only the simulation knows which geoms touched. After a
simulated flight the world's contact episodes
(:class:`groundstation.twin.contacts.ContactEpisode`) are written, one ``MissionEvent``
each on :attr:`logs.Topic.WORLD_CONTACTS`, to ``run.world.mcap`` beside ``run.mcap``
(:func:`logs.world_log_path`), stamped on the flight log's wall clock so the two line up
in ``groundstation review``.
"""

from collections.abc import Callable, Iterable
from pathlib import Path

from groundstation.twin.contacts import ContactEpisode
from logs import EventLevel, FlightLog, Topic


def write_world_log(
    path: Path, episodes: Iterable[ContactEpisode], wall_of: Callable[[float], float]
) -> Path:
    """Write ``episodes`` to a new MCAP file ``path``; ``wall_of`` turns a world time [s]
    into the flight log's wall-clock time [s since the Unix epoch]. Returns ``path``."""
    with FlightLog.open(path, {"world": {"kind": "simulated world (MuJoCo)"}}) as log:
        for episode in episodes:
            stamp = round(wall_of(episode.first_s) * 1e9)
            log.log_event(
                Topic.WORLD_CONTACTS,
                stamp,
                episode.drone_geom,
                episode.other_geom,
                f"{episode.drone_geom} touched {episode.other_geom} for "
                f"{1000 * (episode.last_s - episode.first_s):.0f} ms, "
                f"{1000 * episode.depth_m:.1f} mm deep",
                EventLevel.INFO,
                log_time_ns=stamp,
            )
    return path
