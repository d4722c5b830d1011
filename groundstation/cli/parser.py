"""The ``groundstation`` command: its options (each subcommand's in
:mod:`groundstation.cli.subcommands`); what each subcommand does is in
:mod:`groundstation.cli.commands` and :mod:`groundstation.cli.review`.

Only finished subcommands are listed. Conventions shared by all of them: ``-v``/``-vv``,
``-q`` and ``--log-level`` go before or after the subcommand (the ``-v`` add up, the
top-level ``--log-level`` wins); a mission is the positional argument, a file or a shipped
mission's name (``groundstation missions``),
:data:`~groundstation.config.mission_file.DEFAULT_MISSION` when left out; every ``--help`` shows
the defaults.
"""

import argparse
import logging
import sys

from groundstation import __version__
from groundstation.cli import subcommands
from groundstation.cli.logging_setup import configure_logging
from groundstation.cli.review import add_review_parser
from groundstation.cli.subcommands import MISSION_HELP as MISSION_HELP  # for sim_bridge
from groundstation.errors import ConfigError, HookgraspError

LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
"""What ``--log-level`` accepts (any case)."""


class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: …)`` to an option's help when it has a default worth showing.

    Not for flags and counters, not for ``None`` (the help then says what happens), and not
    when the help already names its default.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or action.nargs == 0
            or default is None
            or default is argparse.SUPPRESS
            or not (action.option_strings or action.nargs in (argparse.OPTIONAL, "*"))
        ):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, list) else str(default)
        return f"{text} (default: {shown.replace('%', '%%')})"


def _output_options(parser: argparse.ArgumentParser, sub: bool) -> None:
    """Add ``-v``, ``-q`` and ``--log-level``: to the top-level parser, or (``sub``) to the
    parent of every subcommand, where they land in ``sub_*`` and only when given."""
    prefix = "sub_" if sub else ""

    def default(value):
        return argparse.SUPPRESS if sub else value

    group = parser.add_argument_group("log output (before or after the subcommand)")
    group.add_argument(
        "-v", "--verbose", action="count", dest=f"{prefix}verbose", default=default(0),
        help="more log output: -v INFO, -vv DEBUG",
    )  # fmt: skip
    group.add_argument(
        "-q", "--quiet", action="store_true", dest=f"{prefix}quiet", default=default(False),
        help="errors only",
    )  # fmt: skip
    group.add_argument(
        "--log-level", type=str.upper, choices=LEVELS, metavar="LEVEL",
        dest=f"{prefix}log_level", default=default(None),
        help=f"one of {', '.join(LEVELS)}; overrides -v and -q (default: WARNING)",
    )  # fmt: skip


def log_level(args: argparse.Namespace) -> int:
    """The level the options ask for: ``--log-level``, else ``-q``, else the ``-v`` count
    (before and after the subcommand added up); the top-level ``--log-level`` wins.

    Raises
    ------
    ConfigError
        If ``-q`` and ``-v`` are both given.
    """
    level = args.log_level or getattr(args, "sub_log_level", None)
    if level is not None:
        return getattr(logging, level)
    verbose = args.verbose + getattr(args, "sub_verbose", 0)
    quiet = args.quiet or getattr(args, "sub_quiet", False)
    if quiet and verbose:
        raise ConfigError("-q and -v contradict each other: give one")
    if quiet:
        return logging.ERROR
    return {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand, in the order ``--help`` lists them."""
    parser = argparse.ArgumentParser(
        prog="groundstation",
        description="Ground station for hook-based aerial grasping from a moving platform.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"hookgrasp {__version__}")
    _output_options(parser, sub=False)
    shared = argparse.ArgumentParser(add_help=False)
    _output_options(shared, sub=True)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, help: str, description: str) -> argparse.ArgumentParser:
        return commands.add_parser(
            name,
            help=help,
            description=description,
            formatter_class=HelpFormatter,
            parents=[shared],
        )

    subcommands.add_check_parser(command)
    subcommands.add_missions_parser(command)
    subcommands.add_plan_parser(command)
    subcommands.add_bench_parser(command)
    subcommands.add_mission_parser(command)
    subcommands.add_analyze_parser(command)
    subcommands.add_lap_parser(command)
    add_review_parser(commands, HelpFormatter, [shared])
    subcommands.add_campaign_parser(command)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        level = log_level(args)
        configure_logging()  # the handler and format; the level is the options'
        logging.getLogger().setLevel(level)
        return args.run(args)
    except HookgraspError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
