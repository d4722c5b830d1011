"""The flight-log writer: one chunked MCAP file per run, written by its own thread.

Callers (asyncio tasks, driver threads) only check their arguments, stamp the receipt time
and append a small tuple to a bounded queue; they never wait for the disk, nor wake the
writer, which takes what was queued every :data:`DRAIN_INTERVAL_S`: a message costs its
caller no switch of threads (waking the writer on each one would hand it the interpreter
lock as often). When the queue is full the message is dropped and counted per topic; the
counts go into the file as a ``hookgrasp.logs.LogStatistics`` message on
:attr:`Topic.LOG_STATISTICS` whenever they change (at most once per flush interval) and at
close, and as the metadata record ``log_statistics``. Sequence numbers are given per topic
at the call, so a dropped message also shows as a gap in ``sequence``.

The writer thread builds and serializes the Protobuf messages and writes chunks of at most
``chunk_size_bytes`` (before compression); it also closes the open chunk every
``flush_interval_s`` and flushes the file, so a process killed with SIGKILL leaves a file
readable (:func:`logs.reader.open_log`) up to the last flush: at most one flush interval
of messages, plus what was still queued, is lost.

Times: ``log_time`` is when the station received the message (``time.time_ns()`` at the
call unless the caller passes its own receipt time), ``publish_time`` is the source's time
(mid-exposure mocap time, drone time mapped to the station clock); both are integer
nanoseconds since the Unix epoch. Protobuf ``timestamp`` fields carry the publish time.
"""

import atexit
import collections
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from logs import schemas
from logs.errors import LogClosedError, LogInputError, LogWriteError
from logs.mcap_sink import McapSink, WriterOptions
from logs.records import (
    EventLevel,
    GainScheduleLog,
    LinkStats,
    PayloadForecastLog,
    PlanLog,
    SceneBox,
    SceneLineStrip,
    SceneMesh,
    ScenePrimitive,
    as_vector,
)

logger = logging.getLogger(__name__)

DRAIN_INTERVAL_S = 0.01
"""How often the writer thread takes what was queued [s]."""


def _time_ns(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise LogInputError(f"{name}: expected integer nanoseconds >= 0, got {value!r}")
    return value


def _text(name: str, value) -> str:
    if not isinstance(value, str):
        raise LogInputError(f"{name}: expected a string, got {type(value).__name__}")
    return value


def _string_map(name: str, data) -> dict[str, str]:
    if not isinstance(data, Mapping) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in data.items()
    ):
        raise LogInputError(f"{name}: expected a mapping of str to str")
    return dict(data)


class FlightLog:
    """One run's MCAP file. Create with :meth:`open`; every ``log_*`` call returns at once.

    All ``log_*`` methods take the ``topic`` (see :class:`Topic`), the source's
    ``publish_time_ns`` and, optionally, ``log_time_ns``, the station's receipt time
    (default: ``time.time_ns()`` now). They raise :class:`LogInputError` on bad arguments and
    :class:`LogClosedError` after :meth:`close`; a full queue only counts a drop. They may be
    called from any thread.
    """

    def __init__(self, path: Path, sink: McapSink, options: WriterOptions) -> None:
        self.path = path
        self.options = options
        self._sink = sink
        self._queue: collections.deque = collections.deque()
        self._closing = threading.Event()
        self._lock = threading.Lock()
        self._closed = False
        self._sequence: dict[str, int] = {}
        self._topic_types: dict[str, str] = {}
        self._dropped: dict[str, int] = {}
        self._high_water = 0
        self._error: BaseException | None = None
        # A daemon thread, closed at exit if the caller forgot to: a forgotten log neither
        # keeps the process alive nor stays unfinished.
        self._thread = threading.Thread(
            target=self._run, name=f"flightlog:{path.name}", daemon=True
        )
        self._thread.start()
        atexit.register(self.close)

    @classmethod
    def open(
        cls,
        path: str | Path,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        options: WriterOptions | None = None,
    ) -> "FlightLog":
        """Create the file, write its header and metadata, and start the writer thread.

        Parameters
        ----------
        path : str or Path
            The new MCAP file; an existing file is replaced.
        metadata : mapping of str to mapping of str to str, optional
            Metadata records, e.g. ``{"mission": {"toml": ...}, "versions": {...}}``. The
            record ``log_library`` with the versions of the log's libraries is added.
        options : WriterOptions, optional
            Queue and chunk settings.

        Raises
        ------
        LogInputError
            If ``metadata`` is not a mapping of names to str → str mappings.
        OSError
            If the file cannot be created.
        """
        options = options or WriterOptions()
        if not isinstance(options, WriterOptions):
            raise LogInputError(f"options: expected WriterOptions, got {options!r:.60}")
        records = {
            _text("metadata name", name): _string_map(f"metadata[{name!r}]", data)
            for name, data in (metadata or {}).items()
        }
        path = Path(path)
        return cls(path, McapSink(path, options, records), options)

    def __enter__(self) -> "FlightLog":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    # --- callers' side ------------------------------------------------------------------

    @property
    def error(self) -> BaseException | None:
        """Why the writer thread stopped writing, or None while it works.

        After a failure every further message is dropped and counted; :meth:`close` raises.
        """
        return self._error

    @property
    def dropped(self) -> dict[str, int]:
        """Messages dropped so far because the queue was full, per topic."""
        with self._lock:
            return dict(self._dropped)

    def _put(self, topic: str, type_name: str, log_time_ns, item_of: Callable) -> None:
        """Give the message its sequence number and queue it, or count it as dropped."""
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        else:
            _time_ns("log_time_ns", log_time_ns)
        with self._lock:
            if self._closed:
                raise LogClosedError(f"{self.path}: log closed, cannot write {topic}")
            known = self._topic_types.setdefault(topic, type_name)
            if known != type_name:
                raise LogInputError(f"topic {topic!r} carries {known}, not {type_name}")
            sequence = self._sequence.get(topic, 0) + 1
            self._sequence[topic] = sequence
            if len(self._queue) >= self.options.queue_size:
                self._dropped[topic] = self._dropped.get(topic, 0) + 1
                return
        self._queue.append(item_of(log_time_ns, sequence & 0xFFFFFFFF))

    def _message(self, topic: str, type_name: str, publish_time_ns, log_time_ns, build, *args):
        topic = _text("topic", topic)
        publish = _time_ns("publish_time_ns", publish_time_ns)
        self._put(
            topic,
            type_name,
            log_time_ns,
            lambda log, seq: ("message", topic, log, publish, seq, build, args),
        )

    def log_pose(
        self,
        topic: str,
        publish_time_ns: int,
        position_m: Sequence[float],
        quaternion_xyzw: Sequence[float],
        frame_id: str = "world",
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Log a body's pose as ``foxglove.PoseInFrame``: position [m], orientation [-]."""
        position = as_vector("position_m", position_m, 3)
        quaternion = as_vector("quaternion_xyzw", quaternion_xyzw, 4)
        _text("frame_id", frame_id)
        self._message(
            topic,
            "foxglove.PoseInFrame",
            publish_time_ns,
            log_time_ns,
            schemas.pose_in_frame,
            frame_id,
            position,
            quaternion,
        )

    def log_transform(
        self,
        topic: str,
        publish_time_ns: int,
        parent_frame_id: str,
        child_frame_id: str,
        translation_m: Sequence[float],
        quaternion_xyzw: Sequence[float],
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Log the child frame's pose in the parent frame as ``foxglove.FrameTransform``."""
        translation = as_vector("translation_m", translation_m, 3)
        quaternion = as_vector("quaternion_xyzw", quaternion_xyzw, 4)
        _text("parent_frame_id", parent_frame_id)
        _text("child_frame_id", child_frame_id)
        self._message(
            topic,
            "foxglove.FrameTransform",
            publish_time_ns,
            log_time_ns,
            schemas.frame_transform,
            parent_frame_id,
            child_frame_id,
            translation,
            quaternion,
        )

    def log_scene(
        self,
        topic: str,
        publish_time_ns: int,
        primitives: Sequence[ScenePrimitive],
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Log 3-D scene entities (boxes, line strips, meshes) as ``foxglove.SceneUpdate``."""
        primitives = list(primitives)
        for primitive in primitives:
            if not isinstance(primitive, SceneBox | SceneLineStrip | SceneMesh):
                raise LogInputError(
                    f"primitives: expected scene primitives, got {type(primitive).__name__}"
                )
        self._message(
            topic,
            "foxglove.SceneUpdate",
            publish_time_ns,
            log_time_ns,
            schemas.scene_update,
            primitives,
        )

    def log_scalars(
        self,
        topic: str,
        publish_time_ns: int,
        values: Mapping[str, float],
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Log named numbers (α, β [rad], tracking errors [m], ...) as ``Scalars``."""
        try:
            named = {_text("name", name): float(value) for name, value in values.items()}
        except (AttributeError, TypeError, ValueError) as exc:
            raise LogInputError(f"values: expected a mapping of str to float: {exc}") from exc
        self._message(
            topic,
            "hookgrasp.logs.Scalars",
            publish_time_ns,
            log_time_ns,
            schemas.scalars_to_proto,
            named,
        )

    def log_forecast(
        self,
        topic: str,
        publish_time_ns: int,
        forecast: PayloadForecastLog,
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Log the twin's payload forecast as ``PayloadForecast``."""
        if not isinstance(forecast, PayloadForecastLog):
            raise LogInputError(f"forecast: expected PayloadForecastLog, got {forecast!r:.60}")
        self._message(
            topic,
            "hookgrasp.logs.PayloadForecast",
            publish_time_ns,
            log_time_ns,
            schemas.forecast_to_proto,
            forecast,
        )

    def log_plan(
        self, topic: str, publish_time_ns: int, plan: PlanLog, *, log_time_ns: int | None = None
    ) -> None:
        """Log a plan (grid, hook path, κ, ε, ν, grasp, solver statistics) as ``Plan``."""
        if not isinstance(plan, PlanLog):
            raise LogInputError(f"plan: expected PlanLog, got {plan!r:.60}")
        self._message(
            topic,
            "hookgrasp.logs.Plan",
            publish_time_ns,
            log_time_ns,
            schemas.plan_to_proto,
            plan,
        )

    def log_gains(
        self,
        topic: str,
        publish_time_ns: int,
        gains: GainScheduleLog,
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Log a gain schedule K(t) as ``GainSchedule``."""
        if not isinstance(gains, GainScheduleLog):
            raise LogInputError(f"gains: expected GainScheduleLog, got {gains!r:.60}")
        self._message(
            topic,
            "hookgrasp.logs.GainSchedule",
            publish_time_ns,
            log_time_ns,
            schemas.gains_to_proto,
            gains,
        )

    def log_event(
        self,
        topic: str,
        publish_time_ns: int,
        from_state: str,
        to_state: str,
        reason: str,
        level: EventLevel = EventLevel.INFO,
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Log a mission state transition and its reason as ``MissionEvent``."""
        for name, value in (("from_state", from_state), ("to_state", to_state), ("reason", reason)):
            _text(name, value)
        try:
            level = EventLevel(level)
        except ValueError as exc:
            raise LogInputError(
                f"level: {level!r} is not one of {[lvl.value for lvl in EventLevel]}"
            ) from exc
        self._message(
            topic,
            "hookgrasp.logs.MissionEvent",
            publish_time_ns,
            log_time_ns,
            schemas.mission_event,
            from_state,
            to_state,
            reason,
            level.value,
        )

    def log_link(
        self, topic: str, publish_time_ns: int, stats: LinkStats, *, log_time_ns: int | None = None
    ) -> None:
        """Log a radio link's statistics as ``LinkStatistics``."""
        if not isinstance(stats, LinkStats):
            raise LogInputError(f"stats: expected LinkStats, got {stats!r:.60}")
        self._message(
            topic,
            "hookgrasp.logs.LinkStatistics",
            publish_time_ns,
            log_time_ns,
            schemas.link_to_proto,
            stats,
        )

    def log_timing(
        self,
        topic: str,
        publish_time_ns: int,
        stage: str,
        duration_s: float,
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """Log how long a stage took (predict, plan, lqr, encode, upload, ...) [s]."""
        _text("stage", stage)
        duration = float(duration_s)
        if not (math.isfinite(duration) and duration >= 0.0):
            raise LogInputError(f"duration_s: expected a finite value >= 0, got {duration_s!r}")
        self._message(
            topic,
            "hookgrasp.logs.Timing",
            publish_time_ns,
            log_time_ns,
            schemas.timing,
            stage,
            duration,
        )

    def log_bundle(
        self,
        topic: str,
        publish_time_ns: int,
        plan_id: int,
        slot: int,
        start_time_s: float,
        duration_s: float,
        data: bytes,
        *,
        log_time_ns: int | None = None,
    ) -> str:
        """Log an uploaded bundle as a ``Bundle`` message and as an attachment.

        Parameters
        ----------
        plan_id, slot : int
            The bundle's plan id and the drone-side slot it went into.
        start_time_s, duration_s : float
            Start time [s, station clock] and duration [s] from the bundle's header.
        data : bytes
            The bundle as uploaded.

        Returns
        -------
        str
            The attachment's name, ``bundle_<plan_id>_<publish_time_ns>.bin``.
        """
        for name, value in (("plan_id", plan_id), ("slot", slot)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise LogInputError(f"{name}: expected an integer >= 0, got {value!r}")
        if not isinstance(data, bytes | bytearray):
            raise LogInputError(f"data: expected bytes, got {type(data).__name__}")
        data = bytes(data)
        name = f"bundle_{plan_id}_{_time_ns('publish_time_ns', publish_time_ns)}.bin"
        self._message(
            topic,
            "hookgrasp.logs.Bundle",
            publish_time_ns,
            log_time_ns,
            schemas.bundle,
            plan_id,
            slot,
            float(start_time_s),
            float(duration_s),
            name,
            data,
        )
        self.attach(name, data, create_time_ns=publish_time_ns, log_time_ns=log_time_ns)
        return name

    def attach(
        self,
        name: str,
        data: bytes,
        media_type: str = "application/octet-stream",
        *,
        create_time_ns: int = 0,
        log_time_ns: int | None = None,
    ) -> None:
        """Queue an attachment (mission file, bundle, ...); counted as dropped if full."""
        _text("name", name)
        _text("media_type", media_type)
        _time_ns("create_time_ns", create_time_ns)
        if not isinstance(data, bytes | bytearray):
            raise LogInputError(f"data: expected bytes, got {type(data).__name__}")
        data = bytes(data)
        self._put(
            f"attachment:{name}",
            "attachment",
            log_time_ns,
            lambda log, _seq: ("attachment", name, media_type, log, create_time_ns, data),
        )

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Queue a metadata record; counted as dropped if the queue is full."""
        _text("name", name)
        record = _string_map("data", data)
        self._put(
            f"metadata:{name}", "metadata", None, lambda _log, _seq: ("metadata", name, record)
        )

    def close(self, timeout_s: float = 30.0) -> None:
        """Write what is queued, the drop counts and the summary, and close the file.

        Idempotent. Blocks until the writer thread is done (at most ``timeout_s``).

        Raises
        ------
        LogWriteError
            If the writer thread failed to write the file (the cause is chained).
        """
        with self._lock:
            already = self._closed
            self._closed = True
        atexit.unregister(self.close)
        if not already:
            self._closing.set()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise LogWriteError(f"{self.path}: writer thread did not finish in {timeout_s} s")
        if self._error is not None:
            raise LogWriteError(f"{self.path}: writing failed: {self._error}") from self._error

    # --- writer thread --------------------------------------------------------------------

    def _run(self) -> None:
        interval = self.options.flush_interval_s
        last_flush = time.monotonic()
        reported: dict[str, int] = {}
        finished = False
        try:
            while True:
                closing = self._closing.wait(DRAIN_INTERVAL_S)
                pending = self._queue
                self._high_water = max(self._high_water, len(pending))
                while pending:  # popleft is atomic: callers may append meanwhile
                    self._write(pending.popleft())
                if closing:
                    break
                if time.monotonic() - last_flush >= interval:
                    dropped = self.dropped
                    if dropped != reported:
                        self._write_statistics(dropped, final=False)
                        reported = dropped
                    self._sink.flush()
                    last_flush = time.monotonic()
            self._write_statistics(self.dropped, final=True)
            self._sink.finish()
            finished = True
        except OSError as exc:
            logger.error("flight log %s: writing failed: %s", self.path, exc)
            self._error = exc
        finally:
            try:
                self._sink.close()
            except OSError as exc:  # the buffered tail could not be written either
                self._error = self._error or exc
            if not finished and self._error is None:
                self._error = LogWriteError("the writer thread stopped; see its traceback")

    def _write(self, item: tuple) -> None:
        kind = item[0]
        if kind == "message":
            _, topic, log_time, publish_time, sequence, build, args = item
            try:
                message = build(publish_time, *args)
                self._sink.write_message(topic, log_time, publish_time, sequence, message)
            except (TypeError, ValueError) as exc:
                logger.warning("flight log: dropped a message on %s: %s", topic, exc)
                with self._lock:
                    self._dropped[topic] = self._dropped.get(topic, 0) + 1
        elif kind == "attachment":
            self._sink.write_attachment(*item[1:])
        elif kind == "metadata":
            self._sink.write_metadata(item[1], item[2])

    def _write_statistics(self, dropped: dict[str, int], final: bool) -> None:
        self._sink.write_statistics(
            time.time_ns(), dropped, self.options.queue_size, self._high_water, final
        )
