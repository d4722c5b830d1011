"""Every ``groundstation`` help page: it exits 0 and shows each option's default."""

import argparse

import pytest

from groundstation.cli.commands import BENCH_WITHOUT_MISSION
from groundstation.cli.parser import build_parser, main
from groundstation.config.mission_file import DEFAULT_MISSION


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def has_default(action: argparse.Action) -> bool:
    """An option whose default the help must show (flags and None say nothing)."""
    return (
        action.nargs != 0
        and action.default is not None
        and action.default is not argparse.SUPPRESS
        and (bool(action.option_strings) or action.nargs in ("?", "*"))
    )


def help_of(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit:
        main([*argv, "--help"])
    assert exit.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: groundstation")
    return " ".join(out.split())  # argparse wraps at spaces only


def test_the_top_level_help_lists_every_subcommand(capsys):
    text = help_of([], capsys)
    for name in subcommands():
        assert f" {name} " in text


@pytest.mark.parametrize("name", sorted(subcommands()))
def test_each_help_exits_0_and_shows_the_defaults(name, capsys):
    text = help_of([name], capsys)
    assert "default: None" not in text and "default: False" not in text
    for action in subcommands()[name]._actions:
        if has_default(action):
            default = action.default
            shown = " ".join(map(str, default)) if isinstance(default, list) else str(default)
            assert f"(default: {shown})" in text, action.option_strings
    for option in ("-v, --verbose", "-q, --quiet", "--log-level LEVEL"):
        assert option in text
    assert f"groundstation {name}" in text


def test_mission_arguments_say_their_default_and_that_names_work(capsys):
    for name in ("check", "plan", "bench", "mission", "analyze"):
        assert "shipped mission's name" in help_of([name], capsys)
        assert "default: rough_terrain" in help_of([name], capsys)


def test_bench_describes_every_benchmark(capsys):
    text = help_of(["bench"], capsys)
    choices = next(a for a in subcommands()["bench"]._actions if a.dest == "what").choices
    for what in choices:
        assert f"{what}: " in text, what


def option_help(command: str, dest: str) -> str:
    """The help text of option ``dest`` of subcommand ``command``, as the page prints it."""
    action = next(a for a in subcommands()[command]._actions if a.dest == dest)
    return " ".join(action.help.split())


def test_bench_runs_says_what_it_counts_for_each_benchmark():
    runs = option_help("bench", "runs")
    choices = next(a for a in subcommands()["bench"]._actions if a.dest == "what").choices
    for what in set(choices) - {"station", "replan"}:
        assert f"{what}: " in runs, what
    assert "station and replan do not use it" in runs
    assert option_help("bench", "replans").startswith("replan only: ")


@pytest.mark.parametrize("what", ["twin", "campaign"])
def test_a_benchmark_without_a_mission_refuses_one(what, capsys):
    assert main(["bench", what, "flight_1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: bench {what} takes no mission (") and "'flight_1'" in err
    assert set(BENCH_WITHOUT_MISSION) == {"twin", "campaign"}
    assert "twin and campaign take none (refused)" in option_help("bench", "mission")


def test_campaign_says_it_keeps_earlier_results_and_what_mission_is(capsys):
    text = help_of(["campaign"], capsys)
    assert "refused if it holds an earlier campaign's results" in text
    assert "--overwrite let --out replace an earlier campaign's results" in text
    assert option_help("campaign", "mission").startswith("the mission when no campaign file")


def test_the_fake_hardware_names_its_mission_positionally_with_the_default():
    from sim_bridge.__main__ import build_parser, parse_arguments

    assert parse_arguments([]).mission == DEFAULT_MISSION
    assert parse_arguments(["flight_3", "--seed", "2"]).mission == "flight_3"
    assert not any("--mission" in a.option_strings for a in build_parser()._actions)


def test_the_fake_hardwares_help_shows_its_defaults_and_log_options(capsys):
    from sim_bridge.__main__ import build_parser, parse_arguments

    with pytest.raises(SystemExit) as exit:
        parse_arguments(["--help"])
    assert exit.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert text.startswith("usage: python -m sim_bridge")
    for action in build_parser()._actions:
        if has_default(action) and action.const is None and "default" not in action.help:
            default = action.default
            shown = " ".join(map(str, default)) if isinstance(default, list) else str(default)
            assert f"(default: {shown})" in text, action.option_strings
    for option in ("-v, --verbose", "-q, --quiet", "--log-level LEVEL"):
        assert option in text
    assert (
        f"mission TOML file, or a shipped mission's name (groundstation missions); "
        f"default: {DEFAULT_MISSION}" in text
    )
    for empty in ("(default: )", "(default: {})", "(default: [])"):
        assert empty not in text
    assert "(repeatable; default: none, tracking is never lost)" in text
    assert "(default: none, each under its role's name: drone, rod, ugv, trailer, payload)" in text
    assert parse_arguments(["-q"]).log_level == "WARNING"
    assert parse_arguments([]).log_level == "INFO"
