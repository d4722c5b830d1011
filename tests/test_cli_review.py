"""``groundstation review``'s modes: web viewer, a running viewer, the figure, and refusals."""

import socket
import sys
import urllib.request

import pytest
from test_logs_roundtrip import write_synthetic_flight

from groundstation.cli import main
from groundstation.cli import review as cli_review


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("review") / "flight.mcap"
    write_synthetic_flight(path)
    return path


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("", 0))
        return probe.getsockname()[1]


def test_web_serves_the_viewer_and_prints_its_url(flight_log, monkeypatch, capsys):
    pages = []

    def fetch_instead_of_waiting() -> None:
        url = capsys.readouterr().out.split("web viewer: ", 1)[1].split()[0]
        with urllib.request.urlopen(url, timeout=10) as page:
            pages.append((url, page.status, page.read()))

    monkeypatch.setattr(cli_review, "wait_for_interrupt", fetch_instead_of_waiting)
    web, grpc = free_port(), free_port()
    argv = ["review", str(flight_log), "--web", "--web-port", str(web), "--grpc-port", str(grpc)]
    assert main(argv) == 0
    ((url, status, body),) = pages
    assert url.startswith(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F")
    assert f"%3A{grpc}%2Fproxy" in url
    assert status == 200 and b"<html" in body.lower()


def test_web_refuses_a_port_in_use(flight_log, capsys):
    with socket.socket() as taken:
        taken.bind(("", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["review", str(flight_log), "--web", "--web-port", str(port)]) == 2
    assert f"port {port} is taken" in capsys.readouterr().err


def test_connect_sends_the_recording_to_a_running_viewer(flight_log, capsys):
    import rerun as rr

    viewer = rr.RecordingStream("stand_in_viewer")
    url = viewer.serve_grpc(grpc_port=free_port())  # what `rerun` listens with
    address = url.removeprefix("rerun+http://").removesuffix("/proxy")
    assert main(["review", str(flight_log), "--connect", address]) == 0
    assert f"sent to the Rerun viewer at {url}" in capsys.readouterr().out
    viewer.disconnect()


def test_connect_without_a_viewer_is_a_clear_error(flight_log, capsys):
    assert main(["review", str(flight_log), "--connect", f"127.0.0.1:{free_port()}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {flight_log}: no Rerun viewer at rerun+http://127.0.0.1:")
    with socket.socket() as listening:
        listening.bind(("127.0.0.1", 0))
        listening.listen()
        port = listening.getsockname()[1]
        assert main(["review", str(flight_log), "--connect", f"ftp://127.0.0.1:{port}"]) == 2
    assert f"--connect ftp://127.0.0.1:{port}: " in capsys.readouterr().err


def test_without_a_display_the_native_viewer_points_at_web_connect_and_save(
    flight_log, monkeypatch, capsys
):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["review", str(flight_log)]) == 2
    err = capsys.readouterr().err
    assert "no display" in err and "--web" in err and "--save" in err
    assert "--connect [ADDR] (a Rerun viewer already running)" in err
    assert "Traceback" not in err


def test_plot_writes_the_figure_beside_the_log_or_where_told(flight_log, tmp_path, capsys):
    assert main(["review", str(flight_log), "--plot"]) == 0
    beside = flight_log.with_suffix(".png")
    assert capsys.readouterr().out.strip() == f"figure: {beside}"
    assert beside.stat().st_size > 1000
    there = tmp_path / "figure.png"
    assert main(["review", str(flight_log), "--plot", str(there)]) == 0
    assert capsys.readouterr().out.strip() == f"figure: {there}"
    assert there.stat().st_size > 1000


@pytest.mark.parametrize(
    "modes", [["--web", "--save", "x.rrd"], ["--plot", "--connect"], ["--save", "x", "--web"]]
)
def test_one_mode_at_a_time(flight_log, modes, capsys):
    with pytest.raises(SystemExit) as exit:
        main(["review", str(flight_log), *modes])
    assert exit.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_web_ports_need_web(flight_log, capsys):
    assert main(["review", str(flight_log), "--web-port", "8000", "--save", "x.rrd"]) == 2
    assert "--web-port and --grpc-port need --web" in capsys.readouterr().err
