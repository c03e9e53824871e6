"""`rigpapr view`'s server against hostile requests, over real HTTP: foreign Host headers (DNS
rebinding), bad Content-Length, out-of-range ports, and SIGTERM leaving no temporary folder."""

from __future__ import annotations

import http.client
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rigpapr_io import save
from rigpapr_io.cli import main as cli_main
from rigpapr_io.commands import view
from rigpapr_io.synthetic import random_asset

ROOT = Path(__file__).resolve().parents[2]


def _fake_three(root: Path) -> Path:
    for f in view._THREE_FILES:
        (root / f).parent.mkdir(parents=True, exist_ok=True)
        (root / f).write_text("export {};\n")
    return root


@pytest.fixture(scope="module")
def glb(tmp_path_factory):
    d = tmp_path_factory.mktemp("viewsrv")
    save(random_asset(n=40, k=2, b=4, frames=3, seed=1), d / "a.glb")
    save(random_asset(n=40, k=2, b=4, frames=3, seed=1), d / "a.gltf")
    return d


def _request(port, method, path, host=None, headers=(), body=b""):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    c.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    if host is not None:
        c.putheader("Host", host)
    for k, v in headers:
        c.putheader(k, v)
    c.endheaders(body or None)
    r = c.getresponse()
    out = r.status, r.read()
    c.close()
    return out


def test_foreign_host_headers_are_refused(glb, tmp_path):
    with view.ViewerServer(glb / "a.glb", _fake_three(tmp_path / "three")) as srv:
        p = srv.port
        assert _request(p, "GET", "/asset.glb", f"127.0.0.1:{p}")[0] == 200
        assert _request(p, "GET", "/", f"localhost:{p}")[0] == 200
        for host in (
            "evil.example",
            f"evil.example:{p}",
            "127.0.0.1",
            f"127.0.0.1:{p + 1}",
            "",
            None,
            f"127.0.0.1:{p}.evil.example",
        ):
            code, body = _request(p, "GET", "/asset.glb", host)
            assert code == 403 and b"glTF" not in body, host
        assert (
            _request(p, "POST", "/capture", "evil.example", [("Content-Length", "3")], b"abc")[0]
            == 403
        )
        assert srv.capture_png is None


def test_bad_content_length_is_400_without_a_traceback(glb, tmp_path):
    three = _fake_three(tmp_path / "three")
    script = f"""
import sys, time
from pathlib import Path
from rigpapr_io.commands import view
srv = view.ViewerServer(Path({str(glb / "a.glb")!r}), Path({str(three)!r}), quiet=False).start()
print(srv.port, flush=True)
sys.stdin.read()
srv.stop()
"""
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        port = int(proc.stdout.readline())
        h = f"127.0.0.1:{port}"
        for bad in ("-5", "abc", "1.5", "+3", "99999999999999999999999"):
            code, _ = _request(port, "POST", "/capture", h, [("Content-Length", bad)])
            assert code in (400, 413), bad
        # a connection that lies about its length and hangs up: the server logs one line at most
        s = socket.create_connection(("127.0.0.1", port), timeout=30)
        s.sendall(f"POST /capture HTTP/1.1\r\nHost: {h}\r\nContent-Length: 100\r\n\r\nabc".encode())
        s.close()
        assert _request(port, "POST", "/capture", h, [("Content-Length", "3")], b"PNG")[0] == 200
    finally:
        _, err = proc.communicate("", timeout=60)
    assert proc.returncode == 0, err
    assert "Traceback" not in err, err
    assert '"POST /capture HTTP/1.1" 400' in err


@pytest.mark.parametrize("port", ["70000", "-1", "http"])
def test_port_out_of_range_is_a_usage_error(glb, port, capsys):
    with pytest.raises(SystemExit) as e:
        cli_main(["view", str(glb / "a.glb"), "--port", port, "--no-browser"])
    assert e.value.code == 2
    assert "--port" in capsys.readouterr().err


def test_sigterm_leaves_no_temporary_folder(glb, tmp_path):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    three = _fake_three(tmp_path / "three")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(tmpdir)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rigpapr_fit.cli",
            "view",
            str(glb / "a.gltf"),
            "--no-browser",
            "--three",
            str(three),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        line = proc.stdout.readline()
        assert "serving" in line, proc.stderr.read()
        assert any(
            p.name.startswith("rigpapr-view-") for p in tmpdir.iterdir()
        )  # the converted .glb is there
        port = int(line.split("127.0.0.1:")[1].split("/")[0])
        assert _request(port, "GET", "/asset.glb", f"127.0.0.1:{port}")[0] == 200
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert list(tmpdir.iterdir()) == []
