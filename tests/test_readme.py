"""The README's two commands: CI runs the second, this file runs the first one's job."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    """The lines of the README's first code block: the main-job and test commands."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", text, re.DOTALL)
    if block is None:
        raise AssertionError("README.md must open with a bash block of two commands")
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_readme_opens_with_two_commands():
    text = (ROOT / "README.md").read_text()
    title, sentence, rest = text.split("\n\n", 2)
    assert title.startswith("# ") and sentence.endswith("."), "a title, one sentence"
    assert rest.startswith("```bash"), "then the commands"
    commands = readme_commands()
    assert len(commands) == 2
    assert all(command.startswith("python3 -m venv .venv") for command in commands)


LINK = re.compile(r"\]\(\s*<?([^)\s>]+)")
"""The target of a Markdown link or image, ``[text](target "title")``."""
IMAGE_TAG = re.compile(r"<img\b[^>]*?\bsrc\s*=\s*[\"']([^\"']+)[\"']", re.IGNORECASE)
"""The source of an HTML image, ``<img src="target">``."""


def repository_targets(text: str, folder: Path) -> list[str]:
    """The links and images of Markdown ``text`` written in ``folder`` that point into the
    repository, as paths from its root (anchors cut off; URLs and bare anchors left out);
    fails for one that points out of the repository."""
    found = set()
    for target in LINK.findall(text) + IMAGE_TAG.findall(text):
        path = target.split("#")[0]
        if not path or re.match(r"[a-z][a-z0-9+.-]*:", path, re.IGNORECASE):
            continue
        resolved = (folder / path).resolve()
        assert resolved.is_relative_to(ROOT), f"{target} lies outside the repository"
        found.add(resolved.relative_to(ROOT).as_posix())
    return sorted(found)


def untracked(paths: list[str]) -> list[str]:
    """Those of ``paths`` that are neither a file git tracks nor a folder holding one."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    files = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.splitlines()
    return [p for p in paths if not any(f == p or f.startswith(f"{p}/") for f in files)]


def test_links_and_images_are_found_in_both_forms_and_outside_ones_refused():
    text = (
        '![a lap](lap.png "one lap") [a doc](<mission_file.md#keys>) '
        '<p><IMG width="40" src="../docs/plan_flight_2.png"></p> [a site](https://mcap.dev) '
        "[here](#top) [mail](mailto:someone@example.org)"
    )
    assert repository_targets(text, ROOT / "docs") == [
        "docs/lap.png",
        "docs/mission_file.md",
        "docs/plan_flight_2.png",
    ]
    with pytest.raises(AssertionError, match="outside the repository"):
        repository_targets("see [the design](../shared/DESIGN.md)", ROOT)
    with pytest.raises(AssertionError, match="outside the repository"):
        repository_targets('<img src="../../shared/figure.png">', ROOT / "docs")
    assert untracked(["docs/lap.png", "docs", "docs/no_such_figure.png"]) == [
        "docs/no_such_figure.png"
    ]


def test_every_link_and_image_of_the_readme_is_tracked_in_the_repository():
    """Relative links and images of the README resolve to files git tracks (a clean clone
    has them), not to untracked or ignored ones."""
    targets = repository_targets((ROOT / "README.md").read_text(), ROOT)
    assert targets, "the README links nothing in the repository"
    assert untracked(targets) == []


@pytest.mark.parametrize("page", sorted((ROOT / "docs").glob("*.md")), ids=lambda p: p.name)
def test_every_link_and_image_of_the_docs_is_tracked_in_the_repository(page):
    assert untracked(repository_targets(page.read_text(), page.parent)) == []


def test_the_first_screen_names_python_and_a_c_compiler():
    """What a machine needs is said before the first section."""
    first_screen = " ".join((ROOT / "README.md").read_text().split("\n## ", 1)[0].split())
    assert "Python 3.11" in first_screen
    assert "C compiler" in first_screen


def report_labels() -> list[str]:
    """The labels of every line :meth:`MissionSummary.report` can print, in its order."""
    from groundstation.mission.report import MissionSummary, StageTiming

    summary = MissionSummary(
        outcome="done", grasped=True, grasp_time_s=9.7, hook_error_at_grasp_m=0.003,
        delivered=True, delivery_error_m=0.009, timings={"plan": StageTiming.of([0.3])},
        replans=1, replans_flown=1, max_replan_s=0.3, transitions=(),
        log_path=Path("f.mcap"), log_dropped=0, faults={}, reaction_p50_s=1.2,
        reaction_p95_s=1.3, shift_reaction_p50_s=0.1, shift_reaction_p95_s=0.1,
        sim_world_lag_s=0.0, speedup_over_real_time=2.0, wall_s=8.0,
        world_log_path=Path("f.world.mcap"), figure_path=Path("f.png"),
    )  # fmt: skip
    return [line.split("  ")[0] for line in summary.report().splitlines() if line[:1] != " "]


def test_the_sample_output_shows_lines_the_summary_prints_in_its_order():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"When it works.*?```text\n(.*?)```", text, re.DOTALL)
    assert block is not None, "README.md shows what the first command prints"
    shown = [line.split("  ")[0] for line in block.group(1).splitlines() if line != "…"]
    labels = report_labels()
    assert set(shown) <= set(labels), set(shown) - set(labels)
    assert [label for label in labels if label in shown] == shown
    assert shown[-3:] == ["log", "world log", "figure"]  # "ending with their paths"


def test_ci_runs_exactly_the_readme_test_command():
    ci_lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert readme_commands()[1] in ci_lines


def _job_of(command: str) -> list[str]:
    """The part after the set-up, with the venv's scripts taken from this interpreter."""
    job = command.split("&&")[-1].split()
    executable = Path(job[0]).name
    return [str(Path(sys.executable).parent / executable), *job[1:]]


def check_mission_run(result: subprocess.CompletedProcess, directory: Path) -> None:
    """The simulated mission ran to a safe end: a summary, a readable log with its plan.

    Exit status 1 means it ended without a grasp (which a loaded machine can cause: the
    simulated hardware must keep real time); anything else is a failure of the run itself.
    That the default grasps and delivers is asserted by the slow end-to-end tests of
    ``tests/test_station_sim.py``.
    """
    from logs import Topic, open_log, world_log_path

    assert result.returncode in (0, 1), result.stderr[-3000:]
    assert "outcome" in result.stdout and "transitions" in result.stdout
    assert ("grasped      yes" in result.stdout) == (result.returncode == 0)
    assert "preflight" in result.stdout and "plan 1" in result.stdout
    (path,) = (directory / "flights").glob("*_rough_terrain.mcap")  # a new file per run
    log = path.relative_to(directory)
    lines = result.stdout.splitlines()
    assert any(line.startswith(f"log          {log}") for line in lines)  # where the log is
    assert Topic.PLAN in set(open_log(path).topics())
    assert f"world log    {world_log_path(log)}" in lines and world_log_path(path).is_file()
    assert f"figure       {log.with_suffix('.png')}" in lines  # the flight's figure beside it
    assert path.with_suffix(".png").is_file()


def test_main_job_runs(tmp_path):
    result = subprocess.run(
        _job_of(readme_commands()[0]),
        capture_output=True,
        text=True,
        timeout=900,
        cwd=tmp_path,
    )
    check_mission_run(result, tmp_path)


@pytest.mark.slow
def test_main_command_on_a_fresh_clone(tmp_path):
    """The whole first command, set-up included, in a clean clone of the committed tree."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    env = {key: value for key, value in os.environ.items() if key != "VIRTUAL_ENV"}
    result = subprocess.run(
        readme_commands()[0],
        shell=True,
        cwd=clone,
        capture_output=True,
        text=True,
        timeout=1800,
        env=env,
    )
    check_mission_run(result, clone)


def test_the_flying_real_hardware_section_and_its_commands():
    """The README's "Flying real hardware" section: every ``groundstation`` line of it
    parses with the station's parser, its ``python -m sim_bridge`` line with sim_bridge's,
    and the hardware-in-the-loop pair meet on sim_bridge's own ports."""
    import argparse
    import shlex

    from groundstation.cli.parser import build_parser
    from sim_bridge.__main__ import build_parser as sim_bridge_parser

    text = (ROOT / "README.md").read_text()
    heading, status = "\n## Flying real hardware\n", "\n## Status of the simulated mission\n"
    assert heading in text, "README.md has no '## Flying real hardware' section"
    assert status in text
    section = text[text.index(heading) + len(heading) : text.index(status)]
    lines = [
        shlex.split(line, comments=True)
        for block in re.findall(r"```bash\n(.*?)```", section, re.DOTALL)
        for line in block.splitlines()
    ]
    lines = [words for words in lines if words]

    def parse(parser: argparse.ArgumentParser, words: list[str]) -> argparse.Namespace:
        try:
            return parser.parse_args(words)
        except SystemExit:
            raise AssertionError(f"README: {shlex.join(words)} does not parse") from None

    station = [w for w in lines if Path(w[0]).name == "groundstation"]
    assert station, "no groundstation command in the section"
    parsed = [parse(build_parser(), words[1:]) for words in station]
    bridges = [w for w in lines if w[1:3] == ["-m", "sim_bridge"]]
    assert len(bridges) == 1, "one python -m sim_bridge line"
    bridge = parse(sim_bridge_parser(), bridges[0][3:])
    loop = [a for a in parsed if a.command == "mission" and a.crazyflie and a.news]
    assert len(loop) == 1, "one groundstation mission line against sim_bridge"
    (args,) = loop
    assert args.mission == bridge.mission
    assert args.crazyflie == f"udp://{bridge.host}:{bridge.port}"
    assert args.natnet == bridge.host and args.news == f"{bridge.host}:{bridge.news_port}"
