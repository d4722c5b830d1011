"""The ``groundstation`` command line.

- :mod:`.parser`: the command's options and subcommands, and :func:`main`, the console
  script (``groundstation = "groundstation.cli:main"``) and ``python -m groundstation.cli``
  (:mod:`.__main__`);
- :mod:`.commands`: what each subcommand does;
- :mod:`.review`: ``groundstation review``, a flight log in Rerun;
- :mod:`.logging_setup`: where the log records go and how they read.
"""

from groundstation.cli.parser import main

__all__ = ["main"]
