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


def test_every_link_and_image_of_the_readme_is_tracked_in_the_repository():
    """Relative links and images of the README resolve to files git tracks (a clean clone
    has them), not to untracked or ignored ones."""
    text = (ROOT / "README.md").read_text()
    targets = {t.split("#")[0] for t in re.findall(r"\]\(([^)]+)\)", text)}
    relative = sorted(t for t in targets if t and "://" not in t)
    assert relative, "the README links nothing in the repository"
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    tracked = subprocess.run(
        ["git", "ls-files", "--", *relative], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    assert sorted(set(tracked)) == relative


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
    from logs import Topic, open_log

    assert result.returncode in (0, 1), result.stderr[-3000:]
    assert "outcome" in result.stdout and "transitions" in result.stdout
    assert ("grasped      yes" in result.stdout) == (result.returncode == 0)
    assert "preflight" in result.stdout and "plan 1" in result.stdout
    (path,) = (directory / "flights").glob("*_rough_terrain.mcap")  # a new file per run
    assert str(path.name) in result.stdout  # the summary says where the log is
    assert Topic.PLAN in set(open_log(path).topics())
    assert path.with_suffix(".png").is_file()  # the flight's figure beside it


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
