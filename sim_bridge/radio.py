"""A radio model between the station and the fake drone: rate cap, latency, bursty loss.

Each direction is a :class:`RadioChannel`, a pure, seeded model that is told when a packet is
handed to it and answers when it arrives (or that it was lost); the fake Crazyflie applies it
to every CRTP packet in and out. What it models (protocols §1.2–1.3):

- packets of at most ``max_size`` bytes (31 for CRTP: a header and 30 payload bytes; 280 for
  a MAVLink 2 frame, the same model then stands for a telemetry radio); bigger ones are
  refused;
- a packet-rate cap (about 500 packets/s each way): each packet occupies the air for
  1 / rate seconds, packets queue behind each other, and a packet that finds more than
  ``queue_limit`` packets waiting is dropped (counted as an overflow);
- a latency with uniform jitter, first in, first out;
- loss from a two-state Gilbert–Elliott chain that advances with time, in air slots of
  1 / ``rate`` seconds, not once per packet (:class:`BurstChain`): it moves good → bad with
  ``p_good_to_bad`` and bad → good with ``p_bad_to_good`` per slot, so a burst lasts
  1 / ``p_bad_to_good`` slots (``mean_burst`` / ``rate`` seconds) on average whatever the
  traffic; a packet sent in the bad state is lost with ``loss_bad``, in the good with
  ``loss_good``. Real loss (interference, the nRF's retries running out) comes in bursts of
  time: on a busy direction a burst takes several packets in a row, on a sparse one (10
  packets/s) consecutive packets are nearly independent. The long-run loss fraction is
  :attr:`RadioConfig.mean_loss` either way. The chain is sampled at the time a packet goes
  on the air (when it leaves the rate cap's queue), and starts in the good state at the
  first packet's; packets in the same slot share the state;
- blackouts: every packet handed over inside a blackout window is lost, both ways with
  :meth:`RadioModel.blackout`; ``--radio-blackout START_S:DURATION_S`` schedules one counted
  from the first packet either direction carries (:class:`BlackoutSchedule`: the station's
  first contact, so the mission's start, in real time and in lockstep alike);
- bit errors (:meth:`RadioChannel.send`): each bit on the air flips with
  ``bit_error_rate``; the carrier's own check (the nRF's CRC-16, MAVLink's CRC-16) catches
  a hit packet, except a fraction ``undetected_errors`` (2⁻¹⁶ for a 16-bit check on random
  errors) delivered with its bits flipped. A caught one is sent again up to
  ``error_retries`` times, each attempt one more air slot (the nRF's automatic
  retransmission; 0 for a MAVLink telemetry radio, which does not resend), and lost when
  every attempt was hit.

A fake may hold the impairment back until the station's link is up (``clean_connect``:
cflib's connection set-up is not resent over ``udp://``, so a lossy radio can stall it);
:func:`radio_from_arguments` then starts clean and :attr:`RadioModel.impairment` holds what
the fake switches on with :meth:`RadioModel.impair`.

The loss is what reaches the application, after the nRF radio's own retransmissions. Note that
cflib's ``udp://`` driver does not resend unanswered requests (``needs_resending`` is
False), so loss during cflib's connection set-up stalls it; connect on a clean radio and
impair it afterwards, or let the link's connect timeout retry.
"""

import argparse
import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from drivers.errors import InputError
from sim_bridge.mocap_dropout import parse_dropout

MAX_PACKET_SIZE = 31
"""Largest CRTP datagram [bytes]: one CRTP header byte and 30 payload bytes."""
MAVLINK_PACKET_SIZE = 280
"""Largest MAVLink 2 frame [bytes] (protocols §2.1)."""


def _probability(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise InputError(f"{name}: expected a probability in [0, 1], got {value!r}")


@dataclass(frozen=True)
class RadioConfig:
    """One direction's imperfections (module docstring)."""

    rate: float = 500.0
    """Packet-rate cap [packets/s]."""
    latency: float = 0.002
    """One-way latency [s]."""
    jitter: float = 0.0
    """Uniform extra latency in [0, jitter] [s]; delivery stays first in, first out."""
    queue_limit: int = 32
    """Packets that may wait for the air before new ones are dropped."""
    loss_good: float = 0.0
    """Loss probability in the good state."""
    loss_bad: float = 0.0
    """Loss probability in the bad (burst) state."""
    p_good_to_bad: float = 0.0
    """Probability of entering a burst per air slot (1 / ``rate`` seconds)."""
    p_bad_to_good: float = 1.0
    """Probability of leaving a burst per air slot (1 / mean burst length [slots])."""
    max_size: int = MAX_PACKET_SIZE
    """Largest packet the radio carries [bytes]."""
    bit_error_rate: float = 0.0
    """Probability that one bit on the air is flipped."""
    undetected_errors: float = 2.0**-16
    """Fraction of packets hit by bit errors that the carrier's check lets through."""
    error_retries: int = 3
    """Times the radio sends a packet again after its check caught bit errors."""

    def __post_init__(self) -> None:
        if type(self.max_size) is not int or self.max_size < 1:
            raise InputError(f"max_size: expected an int ≥ 1 byte, got {self.max_size!r}")
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise InputError(f"rate: expected > 0 packets/s, got {self.rate!r}")
        if not (self.latency >= 0 and self.jitter >= 0):
            raise InputError(f"latency {self.latency!r} and jitter {self.jitter!r} must be ≥ 0 s")
        if type(self.error_retries) is not int or self.error_retries < 0:
            raise InputError(f"error_retries: expected an int ≥ 0, got {self.error_retries!r}")
        if type(self.queue_limit) is not int or self.queue_limit < 1:
            raise InputError(f"queue_limit: expected an int ≥ 1, got {self.queue_limit!r}")
        for name in (
            "loss_good",
            "loss_bad",
            "p_good_to_bad",
            "p_bad_to_good",
            "bit_error_rate",
            "undetected_errors",
        ):
            _probability(name, getattr(self, name))
        if self.p_bad_to_good == 0 and self.p_good_to_bad > 0:
            raise InputError("p_bad_to_good: must be > 0 when bursts can start")

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of packets lost (stationary Gilbert–Elliott chain).

        The same at any traffic: a packet's slot is in the bad state with the stationary
        probability however far apart the packets are.
        """
        bad = self.stationary_bad
        return (1 - bad) * self.loss_good + bad * self.loss_bad

    @property
    def stationary_bad(self) -> float:
        """Long-run fraction of air slots in the bad state (0 if the chain never moves)."""
        total = self.p_good_to_bad + self.p_bad_to_good
        return 0.0 if total == 0 else self.p_good_to_bad / total

    def with_bursty_loss(
        self, mean_loss: float, mean_burst: float = 4.0, loss_bad: float = 1.0
    ) -> "RadioConfig":
        """This configuration with Gilbert–Elliott loss of the given mean and burst length.

        Parameters
        ----------
        mean_loss
            Long-run fraction of packets lost, in [0, ``loss_bad``).
        mean_burst
            Mean burst length [air slots of 1 / ``rate`` s], ≥ 1 (4 slots at 500 packets/s
            is 8 ms).
        loss_bad
            Loss probability inside a burst; the good state is loss-free.
        """
        _probability("loss_bad", loss_bad)
        if not (0 <= mean_loss < loss_bad or mean_loss == 0) or not mean_burst >= 1:
            raise InputError(
                f"mean_loss {mean_loss!r} must lie in [0, loss_bad) and mean_burst "
                f"{mean_burst!r} be ≥ 1 air slot"
            )
        bad = mean_loss / loss_bad
        leave = 1.0 / mean_burst
        return replace(
            self,
            loss_good=0.0,
            loss_bad=loss_bad,
            p_bad_to_good=leave,
            p_good_to_bad=leave * bad / (1 - bad),
        )


@dataclass
class ChannelCounters:
    """What happened to the packets handed to one :class:`RadioChannel`."""

    offered: int = 0
    delivered: int = 0
    lost: int = 0
    """Lost to the Gilbert–Elliott chain."""
    overflowed: int = 0
    """Dropped because the queue for the air was full."""
    blacked_out: int = 0
    """Lost inside a blackout window."""
    garbled: int = 0
    """Hit by bit errors on every attempt and dropped (also counted in ``lost``)."""
    retried: int = 0
    """Attempts sent again after the carrier's check caught bit errors."""
    corrupted: int = 0
    """Hit by bit errors and delivered anyway, with the bits flipped."""


_SLOT_TOLERANCE = 1e-6
"""Slots [fraction of one] by which a time may fall short of a boundary and count as on it.

Queued packets go on the air exactly one slot apart, and rounding must not put one into
its predecessor's slot."""


@dataclass
class BurstChain:
    """The two-state Gilbert–Elliott chain of one direction, advanced in air slots.

    The slots are 1 / ``rate`` seconds long, on a grid that starts at the first time the
    chain is asked about, in the good state. Asked about a later time, the chain advances by
    the whole slots elapsed since the last slot boundary (the remainder is kept: the
    boundary moves by whole slots) and draws its new state from the n-step transition
    probability; asked again within the same slot it answers the same state and draws
    nothing.

    Parameters
    ----------
    rng
        The generator for the state draws (a channel shares its own).
    """

    rng: np.random.Generator
    bad: bool = False
    """The state in the slot last asked about."""
    boundary: float | None = None
    """Start of that slot [s, the caller's clock]; None before the first question."""

    def bad_at(self, time: float, config: RadioConfig) -> bool:
        """Whether the slot holding ``time`` [s] is in the bad state (advancing the chain)."""
        if self.boundary is None:
            self.boundary = time
            return self.bad
        slots = math.floor((time - self.boundary) * config.rate + _SLOT_TOLERANCE)
        if slots <= 0:
            return self.bad
        self.boundary += slots / config.rate
        self.bad = bool(self.rng.random() < self.bad_after(slots, config))
        return self.bad

    def bad_after(self, slots: int, config: RadioConfig) -> float:
        """Probability of the bad state ``slots`` ≥ 0 slots on from the present state.

        The textbook closed form of a two-state Markov chain's n-step transition:
        π_bad + (s − π_bad)·(1 − p − q)^n, with s = 1 if bad now else 0, p = p_good_to_bad,
        q = p_bad_to_good and π_bad = p / (p + q); with p + q = 0 the state never changes
        (the formula gives s whatever π_bad is).
        """
        stationary = config.stationary_bad
        now = 1.0 if self.bad else 0.0
        decay = (1.0 - config.p_good_to_bad - config.p_bad_to_good) ** slots
        return min(1.0, max(0.0, stationary + (now - stationary) * decay))


@dataclass
class RadioChannel:
    """One direction of the radio; pure apart from its seeded generator.

    Parameters
    ----------
    config
        The imperfections; replace at any time with :meth:`configure`.
    rng
        The generator for loss and jitter (seed it for repeatable runs).
    """

    config: RadioConfig
    rng: np.random.Generator
    counters: ChannelCounters = field(default_factory=ChannelCounters)
    _air_free: float = -math.inf
    _last_arrival: float = -math.inf
    _blackouts: list[tuple[float, float]] = field(default_factory=list)
    _chain: BurstChain = field(init=False)
    schedule: "BlackoutSchedule | None" = field(default=None, repr=False, compare=False)
    """Blackouts that start counting at the first packet (:class:`BlackoutSchedule`)."""

    def __post_init__(self) -> None:
        self._chain = BurstChain(self.rng)

    def configure(self, config: RadioConfig) -> None:
        """Use ``config`` from the next packet on."""
        self.config = config

    def blackout(self, start: float, duration: float) -> None:
        """Lose every packet handed over in [start, start + duration) [s, the caller's clock]."""
        if not duration >= 0:
            raise InputError(f"duration: expected ≥ 0 s, got {duration!r}")
        self._blackouts.append((start, start + duration))

    def transmit(self, size: int, now: float) -> float | None:
        """Hand over ``size`` bytes at ``now`` [s]; returns the arrival time, or None if lost.

        Blackouts and the queue limit go by ``now``; the burst state by the time the packet
        goes on the air (``now``, or later if it queues behind others), as that is when the
        radio loses it.
        """
        config, counters = self.config, self.counters
        if not 1 <= size <= config.max_size:
            raise InputError(f"size: expected 1 … {config.max_size} bytes, got {size}")
        counters.offered += 1
        if self.schedule is not None:
            self.schedule.start(now)
        self._blackouts = [(a, b) for a, b in self._blackouts if b > now]
        if any(a <= now < b for a, b in self._blackouts):
            counters.blacked_out += 1
            return None
        airtime = 1.0 / config.rate
        start = max(now, self._air_free)
        if (start - now) / airtime > config.queue_limit:
            counters.overflowed += 1
            return None
        self._air_free = start + airtime
        bad = self._chain.bad_at(start, config)
        if self.rng.random() < (config.loss_bad if bad else config.loss_good):
            counters.lost += 1
            return None
        jitter = config.jitter * self.rng.random() if config.jitter else 0.0
        arrival = max(start + airtime + config.latency + jitter, self._last_arrival)
        self._last_arrival = arrival
        counters.delivered += 1
        return arrival

    def send(self, data: bytes, now: float) -> tuple[float, bytes] | None:
        """Hand over ``data`` at ``now`` [s]: its arrival time and the bytes that arrive, or
        None if lost (:meth:`transmit`, then the bit errors of the module docstring)."""
        arrival = self.transmit(len(data), now)
        config = self.config
        if arrival is None or config.bit_error_rate == 0:
            return None if arrival is None else (arrival, data)
        bits = np.unpackbits(np.frombuffer(data, dtype=np.uint8))
        airtime = 1.0 / config.rate
        for attempt in range(config.error_retries + 1):
            flips = self.rng.random(bits.size) < config.bit_error_rate
            late = attempt * airtime  # each attempt again holds the air for one slot
            if not flips.any():
                break
            if self.rng.random() < config.undetected_errors:
                self.counters.corrupted += 1
                data = np.packbits(bits ^ flips).tobytes()
                break
            if attempt == config.error_retries:
                self.counters.garbled += 1
                self.counters.lost += 1
                self.counters.delivered -= 1
                self._air_free += late
                return None
            self.counters.retried += 1
        self._air_free += late
        self._last_arrival = max(self._last_arrival, arrival + late)
        return arrival + late, data


@dataclass
class BlackoutSchedule:
    """Blackouts of every channel given in seconds from the first packet the radio carries.

    The first packet handed to either direction is the station's first contact (its link's
    connect), the mission's start whenever the fake hardware came up: at it, each
    (start, duration) [s] becomes a :meth:`RadioChannel.blackout` of every channel in
    [first + start, first + start + duration).
    """

    spans: tuple[tuple[float, float], ...]
    channels: tuple[RadioChannel, ...]
    origin: float | None = None
    """Time of the first packet [s, the caller's clock]; None before it."""

    def __post_init__(self) -> None:
        for start, duration in self.spans:
            if not (math.isfinite(start) and start >= 0 and math.isfinite(duration)):
                raise InputError(f"blackout {start!r}:{duration!r}: expected finite, start ≥ 0 s")
            if not duration > 0:
                raise InputError(f"blackout {start!r}:{duration!r}: expected a duration > 0 s")

    def start(self, now: float) -> None:
        """Schedule the blackouts from ``now`` [s], the time of the first packet."""
        if self.origin is not None:
            return
        self.origin = now
        for channel in self.channels:
            channel.schedule = None
            for start, duration in self.spans:
                channel.blackout(now + start, duration)


@dataclass
class RadioModel:
    """Both directions of the radio, from one seed.

    ``uplink`` carries station → drone, ``downlink`` drone → station.
    """

    uplink: RadioChannel
    downlink: RadioChannel
    impairment: RadioConfig | None = None
    """The configuration :meth:`impair` switches to (held back while the link connects)."""

    @classmethod
    def create(
        cls, config: RadioConfig | None = None, seed: int = 0, downlink: RadioConfig | None = None
    ) -> "RadioModel":
        """A radio with ``config`` uplink (and ``downlink``, default the same), seeded."""
        config = config or RadioConfig()
        up_rng, down_rng = np.random.default_rng(seed).spawn(2)
        return cls(RadioChannel(config, up_rng), RadioChannel(downlink or config, down_rng))

    def configure(self, config: RadioConfig, downlink: RadioConfig | None = None) -> None:
        """Reconfigure both directions (the downlink like the uplink unless given)."""
        self.uplink.configure(config)
        self.downlink.configure(downlink or config)

    def blackout(self, start: float, duration: float) -> None:
        """Drop everything, both ways, in [start, start + duration) [s]."""
        self.uplink.blackout(start, duration)
        self.downlink.blackout(start, duration)

    def blackout_from_first_packet(self, spans: Iterable[tuple[float, float]]) -> None:
        """Drop everything, both ways, in each (start, duration) [s] counted from the first
        packet handed to either direction (:class:`BlackoutSchedule`)."""
        spans = tuple((float(start), float(duration)) for start, duration in spans)
        if spans:
            schedule = BlackoutSchedule(spans, (self.uplink, self.downlink))
            self.uplink.schedule = self.downlink.schedule = schedule

    def impair(self) -> bool:
        """Switch to the held-back :attr:`impairment`, once; True if it was switched now."""
        if self.impairment is None:
            return False
        self.configure(self.impairment)
        self.impairment = None
        return True


def add_radio_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the radio's command-line options (``--radio-…``) to ``parser``."""
    group = parser.add_argument_group("radio model (each direction)")
    group.add_argument("--radio-rate", type=float, default=500.0, help="packets/s cap")
    group.add_argument("--radio-latency", type=float, default=0.002, help="one-way latency [s]")
    group.add_argument("--radio-jitter", type=float, default=0.0, help="extra latency [s]")
    group.add_argument("--radio-loss", type=float, default=0.0, help="mean packet loss, 0 … 1")
    group.add_argument(
        "--radio-burst", type=float, default=4.0, help="mean burst [air slots of 1/rate s]"
    )
    group.add_argument(
        "--radio-bit-errors",
        type=float,
        default=0.0,
        help="probability that a bit on the air flips (the carrier's check catches a hit "
        "packet, but for 1 in 65536, and the nRF sends it again up to 3 times)",
    )
    group.add_argument("--radio-seed", type=int, default=0, help="seed of loss and jitter")
    group.add_argument(
        "--radio-blackout",
        metavar="START_S:DURATION_S",
        type=parse_dropout,
        action="append",
        help="both directions silent in [START_S, START_S + DURATION_S), counted from the "
        "first packet, the station's first contact (repeatable)",
    )
    group.add_argument(
        "--radio-clean-connect",
        action="store_true",
        help="no loss until the station's link is up (its first mission command)",
    )


def radio_from_arguments(args: argparse.Namespace, max_size: int = MAX_PACKET_SIZE) -> RadioModel:
    """The :class:`RadioModel` the options of :func:`add_radio_arguments` describe.

    ``max_size`` is the largest packet [bytes] (:data:`MAVLINK_PACKET_SIZE` for MAVLink).
    With ``--radio-clean-connect`` the loss is held back in :attr:`RadioModel.impairment`;
    the ``--radio-blackout`` spans are not (:meth:`RadioModel.blackout_from_first_packet`).
    """
    config = RadioConfig(
        rate=args.radio_rate,
        latency=args.radio_latency,
        jitter=args.radio_jitter,
        max_size=max_size,
        # a MAVLink telemetry radio does not resend; the nRF does
        error_retries=0 if max_size == MAVLINK_PACKET_SIZE else RadioConfig.error_retries,
    )
    impaired = replace(config, bit_error_rate=args.radio_bit_errors)
    if args.radio_loss > 0:
        impaired = impaired.with_bursty_loss(args.radio_loss, mean_burst=args.radio_burst)
    clean = getattr(args, "radio_clean_connect", False)
    radio = RadioModel.create(config if clean else impaired, seed=args.radio_seed)
    if clean and impaired != config:
        radio.impairment = impaired
    radio.blackout_from_first_packet(getattr(args, "radio_blackout", None) or ())
    return radio
