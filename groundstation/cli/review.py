"""``groundstation review LOG``: a flight log in Rerun, or its figure.

One way to look at the log per call: a native viewer (the default), Rerun's web viewer
served from this process (``--web``), a viewer already running (``--connect [ADDR]``), an
``.rrd`` recording (``--save FILE``), or the per-flight figure (``--plot [PNG]``,
:func:`groundstation.flight_figure.render_flight_figure`). Rerun is imported only by the
modes that need it.
"""

import argparse
import socket
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, urlsplit

from groundstation.errors import ConfigError

WEB_PORT = 9090
"""Rerun's default port of the web viewer's page."""
GRPC_PORT = 9876
"""Rerun's default port of the gRPC server a viewer reads a recording from."""
VIEWER_ADDRESS = f"127.0.0.1:{GRPC_PORT}"
"""Where a running Rerun viewer listens by default (``rerun``, and ``connect_grpc``'s default)."""


def add_review_parser(commands, formatter, parents: list[argparse.ArgumentParser]) -> None:
    """Add the ``review`` subcommand to ``commands`` (a subparsers action)."""
    review = commands.add_parser(
        "review",
        help="open a flight log (MCAP) in Rerun with a prepared layout, or plot it",
        description=(
            "3-D scene, planned against flown hook path, rod angles, tracking errors, solver "
            "and link timings, mission events, in a native Rerun viewer; or in Rerun's web "
            "viewer served from here (--web), in a viewer already running (--connect), to an "
            ".rrd file (--save), or as the per-flight figure (--plot), which start no viewer."
        ),
        formatter_class=formatter,
        parents=parents,
    )
    review.add_argument(
        "log",
        type=Path,
        help="MCAP flight log (give it first: --connect and --plot take an optional value)",
    )
    modes = review.add_mutually_exclusive_group()
    modes.add_argument(
        "--web",
        action="store_true",
        help="serve Rerun's web viewer from here and print its URL; runs until Ctrl-C "
        "(Rerun listens on every interface)",
    )
    modes.add_argument(
        "--connect",
        nargs="?",
        const=VIEWER_ADDRESS,
        metavar="ADDR",
        help="send the recording to a Rerun viewer already running at HOST:PORT or at a "
        f"rerun+http://…/proxy URL (ADDR left out: {VIEWER_ADDRESS}, Rerun's default)",
    )
    modes.add_argument(
        "--save", type=Path, metavar="FILE", help="write the recording to this .rrd file"
    )
    modes.add_argument(
        "--plot",
        nargs="?",
        type=Path,
        const=True,
        metavar="PNG",
        help="write the flight's figure to PNG (PNG left out: the log's path with .png)",
    )
    review.add_argument(
        "--web-port", type=int, default=WEB_PORT, metavar="PORT", help="--web: the page's port"
    )
    review.add_argument(
        "--grpc-port", type=int, default=GRPC_PORT, metavar="PORT", help="--web: the data's port"
    )
    review.set_defaults(run=review_command)


def review_command(args: argparse.Namespace) -> int:
    """Run ``review``: 0 when the log was shown or written, 2 when it could not be."""
    from logs.errors import LogError, ViewerError
    from logs.reader import open_log

    if (args.web_port, args.grpc_port) != (WEB_PORT, GRPC_PORT) and not args.web:
        raise ConfigError("--web-port and --grpc-port need --web")
    try:
        loss = open_log(args.log).loss_report()
        if loss is not None:
            print(f"warning: {args.log}: {loss}", file=sys.stderr)
        if args.plot is not None:
            from groundstation.flight_figure import render_flight_figure

            png = None if args.plot is True else args.plot
            print(f"figure: {render_flight_figure(args.log, png)}")
        elif args.save:
            from logs.rerun_view import save_review

            print(f"recording written: {save_review(args.log, args.save)}")
        elif args.connect:
            print(f"recording sent to the Rerun viewer at {connect_review(args.log, args.connect)}")
        elif args.web:
            served = serve_review(args.log, args.web_port, args.grpc_port)
            print(f"web viewer: {served.url}  (Ctrl-C to stop)", flush=True)
            wait_for_interrupt()
        else:
            from logs.rerun_view import spawn_review

            try:
                spawn_review(args.log)
            except ViewerError as error:
                raise ViewerError(
                    f"{error}; use --web (a browser), --connect [ADDR] (a Rerun viewer "
                    "already running) or --save FILE.rrd"
                ) from None
    except (LogError, OSError) as error:
        print(f"error: {args.log}: {error}", file=sys.stderr)
        return 2
    return 0


def connect_review(log: Path, address: str) -> str:
    """Send the review of ``log`` to the viewer at ``address``; return its URL.

    Raises
    ------
    logs.errors.ViewerError
        If the address is malformed, nothing listens there, or what listens does not take
        the recording.
    """
    from logs.errors import ViewerError
    from logs.rerun_view import send_review

    url = address if "://" in address else f"rerun+http://{address}/proxy"
    where = urlsplit(url)
    try:  # at once, where Rerun would try for seconds and then wait as long again to stop
        socket.create_connection((where.hostname, where.port or GRPC_PORT), timeout=5).close()
    except (OSError, ValueError) as error:
        raise ViewerError(f"no Rerun viewer at {url} (start one with `rerun`): {error}") from None

    def connect(recording, blueprint) -> None:
        try:
            recording.connect_grpc(url, default_blueprint=blueprint)
        except RuntimeError as error:
            raise ViewerError(f"--connect {address}: {error}") from None

    recording = send_review(log, connect)
    try:
        recording.flush()
    except RuntimeError as error:
        raise ViewerError(f"no Rerun viewer at {url} (start one with `rerun`): {error}") from None
    recording.disconnect()
    return url


@dataclass(frozen=True)
class WebReview:
    """A review served to Rerun's web viewer; served while this object (its recording) lives."""

    url: str
    """The web viewer's page, pointed at the recording."""
    recording: object
    """The ``rerun.RecordingStream`` whose gRPC server holds the review."""


def serve_review(log: Path, web_port: int = WEB_PORT, grpc_port: int = GRPC_PORT) -> WebReview:
    """Serve the review of ``log``: a gRPC server holds it, an HTTP server the viewer's page.

    Both servers live in this process's Rerun threads and stop with it.

    Raises
    ------
    logs.errors.ViewerError
        If either port is taken (Rerun itself would only log that, from its own thread).
    """
    import rerun as rr

    from logs.errors import ViewerError
    from logs.rerun_view import send_review

    for port in (web_port, grpc_port):
        with socket.socket() as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers bind
            try:
                probe.bind(("", port))
            except OSError as error:
                raise ViewerError(f"port {port} is taken: {error.strerror}") from None
    servers: list[str] = []

    def serve(recording, blueprint) -> None:
        servers.append(recording.serve_grpc(grpc_port=grpc_port, default_blueprint=blueprint))

    recording = send_review(log, serve)
    try:
        rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=servers[0])
    except RuntimeError as error:
        raise ViewerError(f"cannot serve the web viewer: {error}") from None
    recording.flush()
    return WebReview(f"http://127.0.0.1:{web_port}/?url={quote(servers[0], safe='')}", recording)


def wait_for_interrupt() -> None:
    """Block until Ctrl-C (SIGINT)."""
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        print(file=sys.stderr)
