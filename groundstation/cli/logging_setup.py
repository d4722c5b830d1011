"""Logging configuration for the command line; library modules only call ``getLogger``."""

import logging


def configure_logging(verbosity: int = 0) -> None:
    """Send log records to stderr: WARNING by default, INFO with ``-v``, DEBUG with ``-vv``."""
    level = {0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG)
    logging.basicConfig(
        level=level,
        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
