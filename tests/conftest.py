"""Test-wide settings.

Hypothesis' per-example deadline is a timing assertion in disguise: on a shared 2-core machine
an example that takes 0.1 ms once can take 300 ms the next time. Speed is measured by
``groundstation bench``, not here, so the deadline is off for every property test.
"""

from hypothesis import settings

settings.register_profile("hookgrasp", deadline=None)
settings.load_profile("hookgrasp")
