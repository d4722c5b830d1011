"""The radio blackout fault, from a campaign key or a command line to the radio model: the
spec parser's checks, the lockstep run's ``sim_bridge`` options, the real-time launcher's,
and the schedule that silences both directions from the first packet on."""

import pytest

from groundstation.campaign.lockstep import LockstepRun
from groundstation.campaign.runner import real_time_replay_command, replay_command
from groundstation.campaign.spec import campaign_from_document
from groundstation.cli.launcher import sim_arguments
from groundstation.cli.parser import build_parser
from groundstation.errors import ConfigError
from sim_bridge.__main__ import parse_arguments
from sim_bridge.radio import radio_from_arguments


def expanded(**fields):
    document = {"format_version": 1, "mission": "rough_terrain", **fields}
    return campaign_from_document(document).expand()


@pytest.mark.parametrize(
    ("value", "spans"),
    [
        ([10, 0.5], ((10.0, 0.5),)),
        ([[10, 0.5], [30.0, 2]], ((10.0, 0.5), (30.0, 2.0))),
        ([], ()),
    ],
)
def test_a_radio_blackout_key_becomes_the_runs_blackouts(value, spans):
    (run,) = expanded(grid={"faults.radio_blackout": [value]})
    assert run.run.radio_blackouts == spans


def test_a_sampled_radio_blackout_is_one_span_per_run():
    runs = expanded(runs=3, sample={"faults.radio_blackout": {"uniform": [[5, 0.5], [20, 2]]}})
    for run in runs:
        ((start, duration),) = run.run.radio_blackouts
        assert 5 <= start <= 20 and 0.5 <= duration <= 2
    assert len({r.run.radio_blackouts for r in runs}) == 3


@pytest.mark.parametrize(
    "value",
    [[10], [-1, 2], [1, 0], "10:1", 3, [[1, 2], [3]], [True, 1], [1, float("inf")]],
)
@pytest.mark.parametrize("key", ["faults.radio_blackout", "faults.mocap_dropout"])
def test_a_malformed_span_is_refused_before_anything_flies(key, value):
    with pytest.raises(ConfigError, match=key):
        expanded(grid={key: [value]})


def test_a_lockstep_run_refuses_a_bad_span_and_passes_good_ones_to_sim_bridge():
    with pytest.raises(ConfigError, match="radio_blackouts"):
        LockstepRun(radio_blackouts=((2.0, -1.0),))
    run = LockstepRun(radio_blackouts=((2.0, 1.5), (10, 1)), mocap_dropouts=((4, 0.25),))
    args = parse_arguments(run.sim_bridge_arguments())
    assert args.radio_blackout == [(2.0, 1.5), (10.0, 1.0)]
    assert args.mocap_dropout == [(4.0, 0.25)]


def test_the_radio_is_silent_both_ways_in_a_blackout_counted_from_its_first_packet():
    radio = radio_from_arguments(parse_arguments(["--radio-blackout", "1:0.5"]))
    up, down = radio.uplink, radio.downlink
    first = 500.0  # the radio's clock when the station's first packet arrives
    assert up.transmit(10, first) is not None
    assert down.transmit(10, first + 0.01) is not None
    for t in (1.0, 1.2, 1.49):
        assert up.transmit(10, first + t) is None
        assert down.transmit(10, first + t) is None
    assert up.transmit(10, first + 1.5) is not None
    assert down.transmit(10, first + 1.6) is not None
    assert up.counters.blacked_out == down.counters.blacked_out == 3
    assert up.counters.delivered == down.counters.delivered == 2


def test_mission_sim_passes_radio_blackouts_to_sim_bridge_and_lockstep():
    args = build_parser().parse_args(
        ["mission", "--sim", "--radio-blackout", "2:1.5", "--radio-blackout", "10:1"]
    )
    assert args.radio_blackout == [(2.0, 1.5), (10.0, 1.0)]
    extra = sim_arguments(args)
    assert extra[extra.index("--radio-blackout") :] == [
        "--radio-blackout", "2.0:1.5", "--radio-blackout", "10.0:1.0",
    ]  # fmt: skip
    assert parse_arguments(extra).radio_blackout == [(2.0, 1.5), (10.0, 1.0)]
    with pytest.raises(SystemExit):
        build_parser().parse_args(["mission", "--sim", "--radio-blackout", "2"])


def test_both_replay_commands_carry_the_faults_and_real_time_names_what_it_leaves_out(tmp_path):
    (run,) = expanded(
        grid={
            "faults.radio_blackout": [[12, 0.75]],
            "faults.mocap_dropout": [[20, 0.2]],
            "faults.radio_loss": [0.05],
            "faults.mocap_rate_hz": [100],
            "truth.inertia_scale": [1.2],
        }
    )
    mission, log = tmp_path / "m.toml", tmp_path / "logs" / "run_00000.mcap"
    lockstep = replay_command(run, mission, log)
    real_time = real_time_replay_command(run, mission, log)
    shared = "--radio-loss 0.05 --radio-latency 0.002 --mocap-dropout 20.0:0.2 "
    shared += "--radio-blackout 12.0:0.75 --guidance-window 1.0"
    assert lockstep == (
        f"groundstation mission {mission} --sim --lockstep --seed 0 --log {log} --overwrite "
        f"{shared} --mocap-rate 100.0 --truth-inertia-scale 1.2"
    )
    realtime_log = tmp_path / "logs" / "run_00000_realtime.mcap"
    assert real_time == (
        f"groundstation mission {mission} --sim --seed 0 --log {realtime_log} --overwrite "
        f"{shared} --rerun  # left out, lockstep only: --mocap-rate 100.0, "
        "--truth-inertia-scale 1.2"
    )
    (plain,) = expanded()
    assert "#" not in real_time_replay_command(plain, mission, log)
    # the real-time command is one the mission command line takes (the comment aside)
    words = real_time.split("  #")[0].split()[1:]
    args = build_parser().parse_args(words)
    assert args.rerun and args.sim and not args.lockstep
    assert args.radio_blackout == [(12.0, 0.75)]
