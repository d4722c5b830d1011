"""The ``groundstation`` command line: what it lists, what it prints, how it fails."""

import pytest

from groundstation.cli import build_parser, main
from groundstation.mission_file import shipped_missions


def test_only_finished_subcommands_are_listed():
    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command")
    assert sorted(commands.choices) == ["check"]


@pytest.mark.parametrize("name", sorted(shipped_missions()))
def test_check_accepts_every_shipped_mission(name, capsys):
    assert main(["check", str(shipped_missions()[name])]) == 0
    out = capsys.readouterr().out
    assert name in out
    assert "hover before grasp" in out and "hover after grasp" in out
    assert out.rstrip().endswith("the model is consistent")


def test_check_refuses_a_bad_file_with_a_message(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("format_version = 1\nname = 'x'\n")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "bad.toml" in err and "missing" in err
