"""COMMAND_LONG until its COMMAND_ACK (:mod:`drivers.mavlink.commands`), against a scripted
vehicle that answers each sending as told; no sockets."""

import asyncio

import pytest
from pymavlink.dialects.v20 import common as mavlink

from drivers.errors import LinkError
from drivers.mavlink.commands import CommandChannel, result_name, start_refusal
from drivers.protocol.start import StartStatus

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
PARAMS = (1, 0, 0, 0, 0, 0, 0)
VEHICLE = (1, 1)


def ack(result: int, target_system: int = 255, param2: int = 0):
    return mavlink.MAVLink_command_ack_message(ARM, result, 0, param2, target_system, 190)


def scripted(answers: list[list], timeout: float = 0.05) -> tuple[CommandChannel, list]:
    """A channel whose n-th sending is answered with the ACKs of ``answers[n]`` (5 ms apart),
    waiting ``timeout`` [s] for each sending's final answer."""
    sent = []

    def send(message) -> None:
        sent.append(message)
        replies = answers[len(sent) - 1] if len(sent) <= len(answers) else []
        loop = asyncio.get_running_loop()
        for delay, reply in enumerate(replies, start=1):
            loop.call_later(0.005 * delay, channel.on_ack, reply)

    channel = CommandChannel("test://", 255, timeout, 3, send=send, hint=lambda: "; a hint")
    return channel, sent


def test_resent_with_confirmation_counting_up_until_answered():
    channel, sent = scripted([[], [], [ack(mavlink.MAV_RESULT_ACCEPTED)]])
    answer = asyncio.run(channel.run(VEHICLE, ARM, PARAMS, "arm"))
    assert answer.result == mavlink.MAV_RESULT_ACCEPTED
    assert [message.confirmation for message in sent] == [0, 1, 2]
    assert (sent[0].target_system, sent[0].target_component) == VEHICLE


def test_in_progress_keeps_waiting_and_other_stations_acks_are_ignored():
    answers = [[ack(mavlink.MAV_RESULT_DENIED, 42), ack(mavlink.MAV_RESULT_IN_PROGRESS), ack(0)]]
    channel, sent = scripted(answers, timeout=2.0)  # a loaded machine must not resend
    answer = asyncio.run(channel.run(VEHICLE, ARM, PARAMS, "arm"))
    assert answer.result == mavlink.MAV_RESULT_ACCEPTED and len(sent) == 1


def test_no_answer_or_a_refusal_raises_a_link_error_with_the_reason():
    channel, sent = scripted([])
    with pytest.raises(LinkError, match=r"no COMMAND_ACK to arm after 3 × 0.05 s; a hint"):
        asyncio.run(channel.run(VEHICLE, ARM, PARAMS, "arm"))
    assert len(sent) == 3
    channel, _ = scripted([[ack(mavlink.MAV_RESULT_DENIED)]])
    with pytest.raises(LinkError, match="vehicle refused arm: MAV_RESULT_DENIED"):
        asyncio.run(channel.accepted(VEHICLE, ARM, PARAMS, "arm"))


def test_a_dead_link_ends_the_waiting_command():
    channel, _ = scripted([])

    async def scenario():
        waiting = asyncio.create_task(channel.run(VEHICLE, ARM, PARAMS, "arm"))
        await asyncio.sleep(0.01)
        channel.fail_pending(LinkError("test://: gone"))
        await waiting

    with pytest.raises(LinkError, match="gone"):
        asyncio.run(scenario())


def test_a_start_refusal_names_its_status():
    denied = ack(mavlink.MAV_RESULT_DENIED, param2=int(StartStatus.CRC_DIFFERS))
    assert start_refusal(denied) == ("CRC_DIFFERS", StartStatus.CRC_DIFFERS)
    unknown = ack(mavlink.MAV_RESULT_DENIED, param2=255)
    assert start_refusal(unknown) == ("MAV_RESULT_DENIED", None)
    assert start_refusal(ack(mavlink.MAV_RESULT_FAILED)) == ("MAV_RESULT_FAILED", None)
    assert result_name(99) == "99"
