"""The mocap-dropout knob: parsing, and the drone's pose stream stopping inside a span."""

import argparse

import numpy as np
import pytest

from sim_bridge.__main__ import parse_arguments
from sim_bridge.firmware_interface import MocapEchoFirmware
from sim_bridge.mocap_dropout import PoseDropout, in_dropout, parse_dropout


def test_dropouts_parse_and_bad_ones_are_argparse_errors():
    assert parse_dropout("3:2.5") == (3.0, 2.5)
    for bad in ("3", "a:b", "-1:2", "3:0", "nan:1"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_dropout(bad)
    args = parse_arguments(["--mocap-dropout", "1:2", "--mocap-dropout", "10:1"])
    assert args.mocap_dropout == [(1.0, 2.0), (10.0, 1.0)]
    assert in_dropout(args.mocap_dropout, 2.9) and not in_dropout(args.mocap_dropout, 3.0)


def test_poses_inside_a_dropout_never_reach_the_firmware():
    inner, now = MocapEchoFirmware(), [0.0]
    firmware = PoseDropout(inner, [(1.0, 0.5)], lambda: now[0])
    for k in range(200):  # 2 s of poses at 100 Hz
        now[0] = k * 0.01
        firmware.on_pose("drone", np.array([k, 0.0, 0.0]), None, now[0])
    assert inner.poses["drone"] == 150 and firmware.counters["pose_dropout"] == 50
    assert firmware.log_values(2.0)["stateEstimate.x"] == 199.0  # everything else passes


def test_signing_needs_the_mavlink_link():
    with pytest.raises(SystemExit):
        parse_arguments(["--signing-key", "k.key"])
    assert parse_arguments(["--link", "mavlink", "--signing-key", "k.key"]).link == "mavlink"
