"""What the mission-file tests (``test_mission_file_*.py``) share: a minimal valid mission
file and edits of it.

Line numbers asserted by those tests count lines of ``MINIMAL``: change it and they move.
"""

MINIMAL = """\
format_version = 1
name = "minimal"

[ugv]
speed_m_s = 0.6

[grasp]
window_s = [5.5, 8.5]
duration_s = 14.5
zeta = 1.0

[target]
position_m = [1.2, 0.6, 0.25]
yaw_rad = 1.5

[payload]
mass_kg = 0.1

[drone_start]
position_m = [1.0, 1.0, 1.1]
"""


def edited(*replacements: tuple[str, str]) -> str:
    """MINIMAL with each (old, new) replaced once; fails loudly if ``old`` is not there."""
    text = MINIMAL
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text
