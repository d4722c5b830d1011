"""Server ticks of the NatNet high-resolution clock mapped onto the station clock.

A frame's transmit stamp T_tx [ticks] is taken by the server just before it sends the frame;
the station notes its own clock t_rx [s] when the datagram arrives. Then
t_rx − T_tx/f = offset + network delay, with the delay ≥ 0. The offset estimate is the
minimum of that difference over the last ``window`` frames: the frame that travelled fastest
bounds the offset best, and a delayed datagram never pulls the estimate late. Any server
stamp S then lies at S/f + offset on the station clock; in particular the camera
mid-exposure, the best time of a pose (protocols.md §3.3).

The window also bounds the clock skew's effect: 240 frames at 240 Hz is 1 s, over which a
skew of 30 ppm moves the clocks by 30 µs.
"""

from collections import deque

from drivers.errors import InputError


class ClockMap:
    """Offset between a server tick clock and the station clock, from transmit stamps.

    Parameters
    ----------
    frequency
        Ticks per second of the server clock [Hz], > 0.
    window
        Number of recent frames the minimum is taken over, ≥ 1.
    """

    def __init__(self, frequency: int, window: int = 240) -> None:
        if isinstance(frequency, bool) or not isinstance(frequency, int) or frequency <= 0:
            raise InputError(f"frequency: expected a positive integer [Hz], got {frequency!r}")
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise InputError(f"window: expected a positive integer, got {window!r}")
        self._frequency = frequency
        self._offsets: deque[float] = deque(maxlen=window)
        self._base: int | None = None
        self._last_transmit = -1

    def update(self, transmit_ticks: int, receive_time: float) -> None:
        """Add one frame: its transmit stamp [ticks] and its arrival [s, station clock].

        A transmit stamp earlier than the previous one means the server clock restarted;
        the estimate then starts over.
        """
        if self._base is None or transmit_ticks < self._last_transmit:
            self._offsets.clear()
            self._base = transmit_ticks
        self._last_transmit = transmit_ticks
        self._offsets.append(receive_time - self._seconds(transmit_ticks))

    def to_station(self, ticks: int) -> float:
        """A server stamp [ticks] on the station clock [s].

        Raises
        ------
        InputError
            Before the first :meth:`update`.
        """
        if not self._offsets:
            raise InputError("ClockMap.to_station before any update")
        return self._seconds(ticks) + min(self._offsets)

    def duration(self, ticks: int) -> float:
        """A tick count as seconds."""
        return ticks / self._frequency

    def _seconds(self, ticks: int) -> float:
        return (ticks - self._base) / self._frequency
