"""Every ``groundstation`` help page: it exits 0 and shows each option's default."""

import argparse

import pytest

from groundstation.cli.parser import build_parser, main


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
    assert parse_arguments(["-q"]).log_level == "WARNING"
    assert parse_arguments([]).log_level == "INFO"
