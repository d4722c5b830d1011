"""The simulated-clock event loop of the lockstep mission: its clock, its charged executor and
its in-memory datagram network."""

import asyncio

import pytest

from groundstation.campaign.simulated_loop import LockstepError, SimulatedClockLoop


def run(loop: SimulatedClockLoop, coroutine):
    try:
        return loop.run_until_complete(coroutine)
    finally:
        loop.close()


def test_sleeps_move_the_simulated_clock_in_order():
    loop = SimulatedClockLoop(start=10.0)
    woke = []

    async def sleeper(name: str, seconds: float):
        await asyncio.sleep(seconds)
        woke.append((name, asyncio.get_running_loop().time()))

    async def main():
        await asyncio.gather(sleeper("late", 3600.0), sleeper("early", 0.002))

    run(loop, main())
    assert woke == [("early", pytest.approx(10.002)), ("late", pytest.approx(3610.0))]


def test_the_clock_moves_on_its_own_only_up_to_the_next_thing_due():
    loop = SimulatedClockLoop(start=0.0)
    seen = []

    async def stepper():
        """Steps of 2 ms, skipping the loop's round where nothing else is due, as
        WorldRunner.run_stepped does; a timer at 7 ms must find the clock at 7 ms."""
        now = asyncio.get_running_loop()
        loop.call_at(0.007, lambda: seen.append(("timer", now.time())))
        steps = 0.0
        while steps < 0.02:
            steps += 0.002
            if not loop.advance_if_quiet(steps):
                seen.append(("yield", now.time()))
                await asyncio.sleep(steps - now.time())
        seen.append(("done", now.time()))

    run(loop, stepper())
    assert [name for name, _ in seen] == ["yield", "timer", "done"]
    assert seen[0][1] == pytest.approx(0.006)  # 2, 4, 6 ms advanced alone; 8 ms not
    assert seen[1][1] == pytest.approx(0.007)
    assert seen[2][1] == pytest.approx(0.02)


def test_an_executor_call_arrives_after_its_charge_while_others_run():
    seen = []

    def charge(function, args, result):
        seen.append((function.__name__, args, result))
        return 2.5, result + 1

    def triple(x):
        return 3 * x

    loop = SimulatedClockLoop(charge)
    ticks = []

    async def ticker():
        for _ in range(3):
            await asyncio.sleep(1.0)
            ticks.append(asyncio.get_running_loop().time())

    async def main():
        task = asyncio.create_task(ticker())
        result = await asyncio.get_running_loop().run_in_executor(None, triple, 4)
        now = asyncio.get_running_loop().time()
        await task
        return result, now

    result, arrived = run(loop, main())
    assert seen == [("triple", (4,), 12)]
    assert result == 13  # the charge may hand over another result (the charged timings)
    assert arrived == pytest.approx(2.5)
    assert ticks == [pytest.approx(t) for t in (1.0, 2.0, 3.0)]


def test_executor_calls_queue_as_in_the_one_worker_process():
    loop = SimulatedClockLoop(lambda function, args, result: (args[0], result))

    async def main():
        clock = asyncio.get_running_loop()
        first = clock.run_in_executor(None, float, 2.0)
        await asyncio.sleep(0.5)
        second = clock.run_in_executor(None, float, 1.0)  # waits for the first to end
        await first
        done_first = clock.time()
        await second
        done_second = clock.time()
        await asyncio.sleep(5.0)
        third = clock.run_in_executor(None, float, 1.0)  # an idle worker starts at once
        await third
        return done_first, done_second, clock.time()

    first, second, third = run(loop, main())
    assert (first, second, third) == (pytest.approx(2.0), pytest.approx(3.0), pytest.approx(9.0))


def test_a_failing_executor_call_raises_in_the_awaiting_task():
    def broken():
        raise ValueError("bad job")

    async def main():
        await asyncio.get_running_loop().run_in_executor(None, broken)

    with pytest.raises(ValueError, match="bad job"):
        run(SimulatedClockLoop(), main())


def test_waiting_for_what_never_comes_is_a_deadlock_error():
    async def main():
        await asyncio.get_running_loop().create_future()

    with pytest.raises(LockstepError, match="deadlock"):
        run(SimulatedClockLoop(), main())


class Inbox(asyncio.DatagramProtocol):
    def __init__(self):
        self.received = []

    def datagram_received(self, data, addr):
        self.received.append((data, addr, asyncio.get_running_loop().time()))


def test_datagrams_reach_the_bound_address_with_their_source():
    loop = SimulatedClockLoop()

    async def main():
        loop = asyncio.get_running_loop()
        server, server_inbox = await loop.create_datagram_endpoint(
            Inbox, local_addr=("127.0.0.1", 1510)
        )
        client, client_inbox = await loop.create_datagram_endpoint(
            Inbox, remote_addr=("127.0.0.1", 1510)
        )
        await asyncio.sleep(0.5)
        client.sendto(b"ping")
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        _, source, _ = server_inbox.received[0]
        server.sendto(b"pong", source)
        client.sendto(b"to nobody", ("127.0.0.1", 9))
        await asyncio.sleep(0.1)
        return server_inbox.received, client_inbox.received, client.get_extra_info("sockname")

    at_server, at_client, client_address = run(loop, main())
    assert at_server == [(b"ping", client_address, pytest.approx(0.5))]
    assert [d for d, _, _ in at_client] == [b"pong"]
    assert client_address == ("127.0.0.1", 20000)  # port 0: the first free one, in order
    assert loop.network.undelivered == 1


def test_binding_an_address_twice_is_refused():
    async def main():
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(Inbox, local_addr=("127.0.0.1", 7000))
        await loop.create_datagram_endpoint(Inbox, local_addr=("127.0.0.1", 7000))

    with pytest.raises(LockstepError, match="already bound"):
        run(SimulatedClockLoop(), main())


def test_an_endpoint_made_from_a_real_socket_holds_its_port_until_it_closes():
    """The system may hand a freed port to the next socket bound to port 0 (the NatNet
    client binds two that way); a closed real socket would then collide here."""
    import socket

    loop = SimulatedClockLoop()

    async def main():
        first = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        first.bind(("127.0.0.1", 0))
        transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(
            asyncio.DatagramProtocol, sock=first
        )
        held = first.fileno() != -1
        transport.close()
        return held, first.fileno()

    held, after = run(loop, main())
    assert held and after == -1
