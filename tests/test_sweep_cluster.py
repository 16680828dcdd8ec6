"""`ncsm sweep --scheduler`: a real Dask scheduler and two workers on 127.0.0.1, and an unreachable one."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import numpy as np
import pytest

from ncsm.cli import main
from ncsm.experiments.store import read_records, read_sweep
from ncsm.experiments.table import COLUMN_NAMES

BIN = Path(sys.executable).parent
QUICK = """
[start]
distance = [2.0, 5.0]
heading_deg = [-15.0, 15.0]
[target]
height = [0.25, 0.60]
[control]
base = "open-loop"
[run]
duration_s = 1.0
"""
STARTUP_S = 60.0


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=15)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory) -> Iterator[str]:
    """Address of a `dask scheduler` with two single-threaded `dask worker`s, all on 127.0.0.1."""
    from distributed import Client

    d = tmp_path_factory.mktemp("dask")
    info = d / "scheduler.json"
    log = (d / "cluster.log").open("w")
    procs = [subprocess.Popen(
        [BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", info],
        stdout=log, stderr=subprocess.STDOUT,
    )]
    try:
        deadline = time.monotonic() + STARTUP_S
        while not info.is_file():
            assert procs[0].poll() is None and time.monotonic() < deadline, (d / "cluster.log").read_text()
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written whole, but give the writer a moment to close it
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(subprocess.Popen(
                [BIN / "dask", "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--name", f"w{i}", "--local-directory", d / f"w{i}", "--death-timeout", "60"],
                stdout=log, stderr=subprocess.STDOUT,
            ))
        with Client(address, timeout=STARTUP_S) as client:
            client.wait_for_workers(2, timeout=STARTUP_S)
        yield address
    finally:
        _stop(procs[::-1])
        log.close()


def test_sweep_on_a_dask_cluster_equals_the_single_process_run(scheduler, tmp_path, capsys):
    scenario = tmp_path / "quick.toml"
    scenario.write_text(QUICK, encoding="utf-8")
    res = subprocess.run(
        [BIN / "ncsm", "sweep", scenario, "--trials", "8", "--scheduler", scheduler, "--out", tmp_path / "dask"],
        capture_output=True, text=True, timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert f"on Dask cluster {scheduler} (2 workers)" in res.stderr
    assert main(["sweep", str(scenario), "--trials", "8", "--out", str(tmp_path / "local")]) == 0
    assert read_records(tmp_path / "dask") == read_records(tmp_path / "local")
    ta, tb = read_sweep(tmp_path / "dask").table, read_sweep(tmp_path / "local").table
    for name in COLUMN_NAMES:
        np.testing.assert_array_equal(ta[name], tb[name], err_msg=name)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_exits_2_and_writes_nothing(tmp_path, capsys):
    scenario = tmp_path / "quick.toml"
    scenario.write_text(QUICK, encoding="utf-8")
    out = tmp_path / "out"
    address = f"tcp://127.0.0.1:{_closed_port()}"
    rc = main(["sweep", str(scenario), "--trials", "4", "--scheduler", address, "--connect-timeout", "0.5",
               "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--scheduler {address}: cannot reach a Dask scheduler" in err, err
    assert not out.exists()


def test_scheduler_address_of_an_unknown_kind_exits_2(tmp_path, capsys):
    scenario = tmp_path / "quick.toml"
    scenario.write_text(QUICK, encoding="utf-8")
    rc = main(["sweep", str(scenario), "--trials", "4", "--scheduler", "http://127.0.0.1:1", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "cannot reach a Dask scheduler (unknown address scheme 'http'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@contextmanager
def _tcp_service(greeting: bytes | None) -> Iterator[str]:
    """A TCP service on 127.0.0.1 that is not Dask: on each connection it sends ``greeting`` and waits
    for the client to close, or (None) closes at once. Yields its tcp:// address."""
    server = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def serve() -> None:
        server.settimeout(0.1)
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            with conn:
                if greeting is not None:
                    conn.sendall(greeting)
                    conn.settimeout(5.0)
                    with suppress(OSError):
                        conn.recv(1)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(5.0)
        server.close()


@pytest.mark.parametrize(
    ("greeting", "why"),
    [
        (b"", "no Dask handshake within 0.5 s"),  # an HTTP server waits for the request
        (b"HTTP/1.0 400 Bad Request\r\n\r\n", "its first bytes b'HTTP/1.0' are not a Dask handshake"),
        (b"SSH-2.0-OpenSSH_9.6\r\n", "its first bytes b'SSH-2.0-' are not a Dask handshake"),
        (None, "it closed the connection without a Dask handshake"),
    ],
)
def test_a_tcp_service_that_is_not_dask_exits_2_and_writes_nothing(tmp_path, capsys, greeting, why):
    scenario = tmp_path / "quick.toml"
    scenario.write_text(QUICK, encoding="utf-8")
    out = tmp_path / "out"
    with _tcp_service(greeting) as address:
        rc = main(["sweep", str(scenario), "--trials", "4", "--scheduler", address, "--connect-timeout", "0.5",
                   "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert err == f"ncsm: error: --scheduler {address}: not a Dask scheduler ({why})\n", err
    assert not out.exists()


def test_workers_and_scheduler_are_exclusive(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["sweep", "x.toml", "--trials", "4", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1", "--out", "o"])
    assert e.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
