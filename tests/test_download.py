"""Downloads against a real HTTP server on 127.0.0.1: resume after a drop, checksums, 404, mirror, lock."""

from __future__ import annotations

import hashlib
import http.server
import json
import threading
from pathlib import Path

import pytest
import yaml

from einexus.data.download import MIRROR_ENV, DownloadError, RemoteFile, fetch

PAYLOAD = bytes(range(256)) * 4096  # 1 MiB


class Handler(http.server.BaseHTTPRequestHandler):
    """Serves ``files``; honours ``Range``; ``drop_once`` names files whose first reply stops halfway."""

    files: dict[str, bytes] = {}
    drop_once: set[str] = set()
    ranges_seen: list[str] = []

    def do_GET(self):  # noqa: N802 - the http.server API
        name = self.path.lstrip("/")
        if name not in self.files:
            self.send_error(404, "Not Found")
            return
        body = self.files[name]
        start = 0
        header = self.headers.get("Range")
        self.ranges_seen.append(header or "")
        if header:
            start = int(header.split("=")[1].split("-")[0])
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
        else:
            self.send_response(200)
        self.send_header("Content-Length", str(len(body) - start))
        self.end_headers()
        if name in self.drop_once:
            self.drop_once.discard(name)
            self.wfile.write(body[start : start + (len(body) - start) // 2])
            self.wfile.flush()
            self.connection.shutdown(2)  # the peer sees the connection close mid-body
            return
        self.wfile.write(body[start:])

    def log_message(self, *args):  # keep test output quiet
        pass


@pytest.fixture
def server():
    Handler.files = {"mvsec/indoor_flying4_data.hdf5": PAYLOAD, "small.txt": b"hello\n"}
    Handler.drop_once = set()
    Handler.ranges_seen = []
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def test_a_dropped_connection_resumes_with_a_range_request(server, tmp_path, monkeypatch):
    monkeypatch.delenv(MIRROR_ENV, raising=False)
    Handler.drop_once = {"mvsec/indoor_flying4_data.hdf5"}
    remote = RemoteFile(f"{server}/mvsec/indoor_flying4_data.hdf5", "indoor_flying4_data.hdf5", sha(PAYLOAD))
    dest = fetch(remote, tmp_path / "raw" / "indoor_flying4_data.hdf5", backoff_s=0.01)
    assert dest.read_bytes() == PAYLOAD
    assert Handler.ranges_seen[0] == "" and Handler.ranges_seen[1] == f"bytes={len(PAYLOAD) // 2}-"
    assert not list(dest.parent.glob("*.part"))
    fetch(remote, dest)  # present and verified: no new request
    assert len(Handler.ranges_seen) == 2


def test_a_checksum_mismatch_is_an_error_and_the_bad_file_is_removed(server, tmp_path, monkeypatch):
    monkeypatch.delenv(MIRROR_ENV, raising=False)
    remote = RemoteFile(f"{server}/small.txt", "small.txt", "0" * 64)
    dest = tmp_path / "small.txt"
    with pytest.raises(DownloadError, match=r"small.txt: sha256 [0-9a-f]{64} does not match 0{64}") as err:
        fetch(remote, dest)
    assert "\n" not in str(err.value) and remote.url in str(err.value)
    assert not dest.exists() and not list(tmp_path.iterdir())


def test_a_404_and_an_unreachable_host_are_one_line_errors(server, tmp_path, monkeypatch):
    monkeypatch.delenv(MIRROR_ENV, raising=False)
    with pytest.raises(DownloadError, match="answered HTTP 404"):
        fetch(RemoteFile(f"{server}/missing.hdf5", "missing.hdf5"), tmp_path / "missing.hdf5")
    dead = RemoteFile("http://127.0.0.1:9/x.zip", "x.zip")  # the discard port: nothing listens
    with pytest.raises(
        DownloadError, match=r"cannot download http://127.0.0.1:9/x.zip .*place x.zip at"
    ) as err:
        fetch(dead, tmp_path / "x.zip", retries=1, backoff_s=0.01, timeout_s=2)
    assert "\n" not in str(err.value) and MIRROR_ENV in str(err.value)
    assert not (tmp_path / "x.zip").exists() and not (tmp_path / "missing.hdf5").exists()


def test_an_unpublished_checksum_is_pinned_then_enforced(server, tmp_path, monkeypatch):
    monkeypatch.delenv(MIRROR_ENV, raising=False)
    lock = tmp_path / "checksums.lock.json"
    remote = RemoteFile(f"{server}/small.txt", "small.txt")
    fetch(remote, tmp_path / "a" / "small.txt", lock=lock)
    assert json.loads(lock.read_text()) == {"small.txt": sha(b"hello\n")}
    Handler.files["small.txt"] = b"changed\n"  # the host now serves other bytes under the same name
    with pytest.raises(DownloadError, match="does not match"):
        fetch(remote, tmp_path / "b" / "small.txt", lock=lock)


def test_a_mirror_folder_stands_in_for_the_network(tmp_path, monkeypatch):
    mirror = tmp_path / "mirror"
    mirror.mkdir()
    (mirror / "boxes_6dof.zip").write_bytes(b"zip bytes")
    monkeypatch.setenv(MIRROR_ENV, str(mirror))
    remote = RemoteFile(
        "https://rpg.ifi.uzh.ch/datasets/davis/boxes_6dof.zip", "boxes_6dof.zip", sha(b"zip bytes")
    )
    assert fetch(remote, tmp_path / "ec" / "boxes_6dof.zip").read_bytes() == b"zip bytes"
    with pytest.raises(DownloadError, match="the mirror .* has no other.zip"):
        fetch(RemoteFile("https://example.org/other.zip", "other.zip"), tmp_path / "ec" / "other.zip")
    assert not Path(tmp_path / "ec" / "other.zip").exists()


def test_firenet_weights_download_from_their_upstream_path_verified_by_the_configs_sha256(
    server, tmp_path, monkeypatch
):
    """The real released file, served where EVREAL publishes it; a dropped transfer resumes, the config's
    sha256 verifies it, and the network loads it as the official FireNet. A mirror serves it offline."""
    from conftest import ROOT, shared_file

    from einexus.models.reconstruction import load_reconstructor
    from einexus.steps.reconstruction import download_firenet_step

    weights = shared_file("weights/firenet/model.pth")
    monkeypatch.delenv(MIRROR_ENV, raising=False)
    config = yaml.safe_load((ROOT / "config.yaml").read_text())
    path = "ercanburak/EVREAL/raw/main/pretrained/FireNet/model.pth"
    assert config["baselines"]["firenet"]["url"].endswith(path)
    Handler.files[path] = weights.read_bytes()
    Handler.drop_once = {path}
    params = {
        "baselines": {"firenet": {**config["baselines"]["firenet"], "url": f"{server}/{path}"}},
        "download": {"mirror": None, "retries": 3},
    }
    download_firenet_step(params, tmp_path / "firenet.pth")
    assert Handler.ranges_seen[1].startswith("bytes=")  # resumed
    _, source = load_reconstructor("firenet", tmp_path / "firenet.pth")
    assert source.startswith("official (EVREAL FireNet, sha256 a64af319")
    offline = {**params, "download": {"mirror": str(weights.parents[1]), "retries": 1}}
    offline["baselines"] = {
        "firenet": {**params["baselines"]["firenet"], "url": "http://127.0.0.1:9/model.pth"}
    }
    download_firenet_step(offline, tmp_path / "from_mirror.pth")
    assert (tmp_path / "from_mirror.pth").read_bytes() == weights.read_bytes()
    Handler.files[path] = b"not the release"
    with pytest.raises(DownloadError, match="does not match a64af319"):
        download_firenet_step(params, tmp_path / "tampered.pth")
    assert not (tmp_path / "tampered.pth").exists()
