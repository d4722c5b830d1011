"""An asyncio event loop on a simulated clock, with an in-memory datagram network.

The lockstep mission (:mod:`groundstation.campaign.lockstep`) runs the station, the fake
hardware and the world in one such loop. Written by hand because asyncio has no steppable
clock (the pattern of PX4 SITL's lockstep and AirSim's clock, in an event loop):

- :meth:`SimulatedClockLoop.time` is the simulated clock; the selector never waits: when no
  callback is ready it moves the clock to the next timer, so a sleep of 2 ms costs no wall
  time and a second of computation costs no simulated time;
- ``run_in_executor`` runs the call on the spot; ``charge(call, args, result)`` says how
  many simulated seconds it took and what to deliver, and the result arrives that much
  later: the station's worker jobs take the simulated time its real machine would need
  (:mod:`groundstation.campaign.latency`), while the world goes on meanwhile. The calls
  queue as in the station's one worker process: a call made while an earlier one is still
  being charged begins when that one ends;
- ``create_datagram_endpoint`` binds an endpoint of :class:`DatagramNetwork` instead of a
  socket (a socket passed in is only read for its address); ``sendto`` hands the datagram to
  the endpoint at that address in the same instant, and a datagram to nobody is lost, as UDP
  is. Nothing touches the operating system's network.

Everything is single-threaded: the same inputs give the same order of events.
"""

import asyncio
import selectors
import socket
from collections.abc import Callable

from groundstation.errors import HookgraspError


class LockstepError(HookgraspError, RuntimeError):
    """The simulated loop cannot go on (nothing left to wait for, or a bad endpoint)."""


Charge = Callable[[Callable, tuple, object], tuple[float, object]]
"""(function, arguments, result) of a worker call → (simulated seconds it took [s], the
result to deliver)."""


def _no_charge(function: Callable, args: tuple, result: object) -> tuple[float, object]:
    return 0.0, result


class _ClockSelector(selectors.BaseSelector):
    """A selector that never waits: ``select(timeout)`` advances the clock by ``timeout``."""

    def __init__(self, loop: "SimulatedClockLoop") -> None:
        self._loop = loop
        self._keys: dict[int, selectors.SelectorKey] = {}

    def register(self, fileobj, events, data=None):
        fd = fileobj if isinstance(fileobj, int) else fileobj.fileno()
        key = selectors.SelectorKey(fileobj, fd, events, data)
        self._keys[fd] = key
        return key

    def unregister(self, fileobj):
        fd = fileobj if isinstance(fileobj, int) else fileobj.fileno()
        return self._keys.pop(fd)

    def select(self, timeout=None):
        if timeout is None:
            raise LockstepError("simulated loop: no callback and no timer left (deadlock)")
        self._loop.advance(timeout)
        return []

    def get_map(self):
        return dict(self._keys)

    def close(self) -> None:
        self._keys.clear()


class SimulatedClockLoop(asyncio.SelectorEventLoop):
    """An event loop whose clock is simulated (module docstring).

    Parameters
    ----------
    charge
        Simulated duration of each ``run_in_executor`` call [s]; none by default.
    start
        The clock's reading at start [s].
    """

    def __init__(self, charge: Charge = _no_charge, start: float = 0.0) -> None:
        self._now = float(start)
        self._charge = charge
        self._worker_free_at = self._now
        self.network = DatagramNetwork(self)
        super().__init__(_ClockSelector(self))

    def time(self) -> float:
        return self._now

    def advance(self, seconds: float) -> None:
        """Move the clock ``seconds`` [s] ahead (the selector's wait)."""
        if seconds > 0:
            self._now += seconds

    def advance_if_quiet(self, until: float) -> bool:
        """Move the clock to ``until`` [s] if nothing is due before or at it: no callback
        ready and no timer until then. A caller that steps a simulation on this clock
        (:meth:`sim_bridge.world_runner.WorldRunner.run_stepped`) steps on without a round
        of the loop, which is what the loop would have done with nothing else to run."""
        if self._ready or until < self._now:
            return False
        if self._scheduled and self._scheduled[0].when() <= until:
            return False
        self._now = until
        return True

    def run_in_executor(self, executor, func, *args):
        future = self.create_future()
        try:
            result = func(*args)
        except Exception as error:  # delivered to the awaiting task, as an executor would
            self.call_soon(future.set_exception, error)
            return future
        delay, result = self._charge(func, args, result)
        done = max(self._now, self._worker_free_at) + max(0.0, float(delay))
        self._worker_free_at = done
        self.call_at(done, _resolve, future, result)
        return future

    async def getaddrinfo(self, host, port, *, family=0, type=0, proto=0, flags=0):
        return socket.getaddrinfo(
            host, port, family=family, type=type, proto=proto, flags=flags | socket.AI_NUMERICHOST
        )

    async def create_datagram_endpoint(
        self, protocol_factory, local_addr=None, remote_addr=None, *, sock=None, **_options
    ):
        if sock is not None:
            local_addr = sock.getsockname()[:2]  # its address is all the network needs of it
        protocol = protocol_factory()
        transport = self.network.bind(protocol, local_addr, remote_addr)
        transport.socket = sock  # held open while the endpoint lives: the system would hand
        # its port to the next socket bound to port 0, which then collides in this network
        protocol.connection_made(transport)  # before the endpoint is handed out, as asyncio's
        return transport, protocol


def _resolve(future: asyncio.Future, result: object) -> None:
    if not future.cancelled():
        future.set_result(result)


class SimulatedDatagramTransport(asyncio.DatagramTransport):
    """One endpoint of a :class:`DatagramNetwork`."""

    def __init__(self, network: "DatagramNetwork", protocol, local, remote) -> None:
        super().__init__()
        self._network = network
        self._protocol = protocol
        self.local = local
        self.remote = remote
        self.socket = None
        """The real socket whose address this endpoint took, if it was made from one."""
        self._closing = False

    def get_extra_info(self, name, default=None):
        if name == "sockname":
            return self.local
        if name == "peername":
            return self.remote
        return default

    def sendto(self, data, addr=None) -> None:
        if self._closing:
            return
        target = addr if addr is not None else self.remote
        if target is None:
            raise LockstepError(f"datagram from {self.local}: no address to send to")
        self._network.deliver(bytes(data), self.local, (str(target[0]), int(target[1])))

    def is_closing(self) -> bool:
        return self._closing

    def close(self) -> None:
        if self._closing:
            return
        self._closing = True
        if self.socket is not None:
            self.socket.close()
        self._network.unbind(self)
        self._network.loop.call_soon(self._protocol.connection_lost, None)

    def abort(self) -> None:
        self.close()

    def received(self, data: bytes, source) -> None:
        if not self._closing:
            self._protocol.datagram_received(data, source)


class DatagramNetwork:
    """Endpoints by (host, port); datagrams reach them in the instant they are sent.

    Port 0 gets the next free port from 20000 on, in binding order (so the same run gets the
    same ports; below the system's ephemeral range, which sockets bound before they reach
    the loop took theirs from); an endpoint bound to 0.0.0.0 receives what is sent to its
    port on any host and sends from 127.0.0.1, as on loopback.
    """

    def __init__(self, loop: SimulatedClockLoop) -> None:
        self.loop = loop
        self._endpoints: dict[tuple[str, int], SimulatedDatagramTransport] = {}
        self._next_port = 20000
        self.undelivered = 0
        """Datagrams sent to an address nobody was bound to."""

    def bind(self, protocol, local, remote) -> SimulatedDatagramTransport:
        host, port = ("127.0.0.1", 0) if local is None else (str(local[0]), int(local[1]))
        if port == 0:
            while any(p == self._next_port for _, p in self._endpoints):
                self._next_port += 1
            port = self._next_port
            self._next_port += 1
        if (host, port) in self._endpoints:
            raise LockstepError(f"simulated network: {host}:{port} is already bound")
        remote = None if remote is None else (str(remote[0]), int(remote[1]))
        transport = SimulatedDatagramTransport(self, protocol, (host, port), remote)
        self._endpoints[(host, port)] = transport
        return transport

    def unbind(self, transport: SimulatedDatagramTransport) -> None:
        self._endpoints.pop(transport.local, None)

    def deliver(self, data: bytes, source, target) -> None:
        endpoint = self._endpoints.get(target) or self._endpoints.get(("0.0.0.0", target[1]))
        if endpoint is None:
            self.undelivered += 1
            return
        if source[0] == "0.0.0.0":
            source = ("127.0.0.1", source[1])
        self.loop.call_soon(endpoint.received, data, source)


__all__ = ["DatagramNetwork", "LockstepError", "SimulatedClockLoop"]
