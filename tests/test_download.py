"""``python -m explore.maps.download`` against an HTTP server on the loopback address: a good
download, a resumed one, a restart where the server ignores the range, an interrupted one, and a
bad checksum refused."""

import hashlib
import io
import json
import random
import subprocess
import tarfile
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from explore.maps.download import checksum_of, main


def small_archive() -> bytes:
    """A ``json.tar.gz`` of three HouseExpo-style maps, about 60 KB (several reads)."""
    noise = random.Random(0)
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        for i in range(3):
            verts = [[noise.uniform(0, 20), noise.uniform(0, 20)] for _ in range(1000)]
            data = json.dumps({"id": f"map{i}", "verts": verts}).encode()
            info = tarfile.TarInfo(f"json/map{i}.json")
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


ARCHIVE = small_archive()
SHA256 = hashlib.sha256(ARCHIVE).hexdigest()


class ArchiveServer(ThreadingHTTPServer):
    """Serves :data:`ARCHIVE` at every path, honouring ``Range: bytes=N-`` unless
    ``ignore_range``; stops after ``cut_after`` bytes of a response when set."""

    def __init__(self) -> None:
        super().__init__(("127.0.0.1", 0), ArchiveHandler)
        self.ignore_range = False
        self.cut_after: int | None = None
        self.requests: list[tuple[str | None, int]] = []  # (Range header, bytes sent)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/HouseExpo/json.tar.gz"


class ArchiveHandler(BaseHTTPRequestHandler):
    def do_GET(self) -> None:
        server: ArchiveServer = self.server
        asked = self.headers.get("Range")
        start = 0
        if asked and not server.ignore_range:
            start = int(asked.removeprefix("bytes=").removesuffix("-"))
        if start >= len(ARCHIVE):
            self.send_response(416)
            self.send_header("Content-Range", f"bytes */{len(ARCHIVE)}")
            self.end_headers()
            server.requests.append((asked, 0))
            return
        body = ARCHIVE[start:]
        self.send_response(206 if start else 200)
        if start:
            self.send_header("Content-Range", f"bytes {start}-{len(ARCHIVE) - 1}/{len(ARCHIVE)}")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if server.cut_after is not None:
            body = body[: server.cut_after]
        server.requests.append((asked, len(body)))
        self.wfile.write(body)

    def log_message(self, *args) -> None:  # keep the test output quiet
        pass


@pytest.fixture
def server():
    server = ArchiveServer()
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server
    server.shutdown()
    server.server_close()


def fetch(server: ArchiveServer, out, sha256: str = SHA256):
    return main(["--url", server.url, "--sha256", sha256, "--out", str(out)])


def test_download_writes_the_verified_archive_and_says_where(server, tmp_path, capsys):
    out = tmp_path / "data" / "json.tar.gz"
    assert fetch(server, out) == out
    assert out.read_bytes() == ARCHIVE
    assert sorted(p.name for p in out.parent.iterdir()) == ["json.tar.gz"]
    said = capsys.readouterr().out
    assert str(out) in said and "EXPLORE_HOUSEEXPO" in said


def test_download_resumes_a_partial_file_with_a_range_request(server, tmp_path):
    out = tmp_path / "json.tar.gz"
    half = len(ARCHIVE) // 2
    (tmp_path / "json.tar.gz.part").write_bytes(ARCHIVE[:half])
    fetch(server, out)
    assert out.read_bytes() == ARCHIVE
    assert server.requests == [(f"bytes={half}-", len(ARCHIVE) - half)]
    assert not (tmp_path / "json.tar.gz.part").exists()


def test_download_starts_over_when_the_server_ignores_the_range(server, tmp_path):
    server.ignore_range = True
    out = tmp_path / "json.tar.gz"
    (tmp_path / "json.tar.gz.part").write_bytes(b"stale bytes of another file")
    fetch(server, out)
    assert out.read_bytes() == ARCHIVE
    assert server.requests[0][1] == len(ARCHIVE)


def test_interrupted_download_leaves_only_the_part_and_a_rerun_finishes_it(server, tmp_path):
    out = tmp_path / "json.tar.gz"
    server.cut_after = len(ARCHIVE) // 3
    with pytest.raises(SystemExit, match="rerun to resume"):
        fetch(server, out)
    assert not out.exists()
    assert (tmp_path / "json.tar.gz.part").read_bytes() == ARCHIVE[: len(ARCHIVE) // 3]
    server.cut_after = None
    fetch(server, out)
    assert out.read_bytes() == ARCHIVE
    assert server.requests[-1][0] == f"bytes={len(ARCHIVE) // 3}-"


def test_bad_checksum_is_refused_and_the_download_kept_aside(server, tmp_path):
    out = tmp_path / "json.tar.gz"
    wrong = "0" * 64
    with pytest.raises(SystemExit, match=f"sha256 {SHA256}, not the expected {wrong}"):
        fetch(server, out, sha256=wrong)
    assert not out.exists() and not (tmp_path / "json.tar.gz.part").exists()
    assert (tmp_path / "json.tar.gz.bad").read_bytes() == ARCHIVE


def test_an_existing_archive_with_another_checksum_is_left_alone(server, tmp_path):
    out = tmp_path / "json.tar.gz"
    out.write_bytes(b"someone else's file")
    with pytest.raises(SystemExit, match="already exists"):
        fetch(server, out)
    assert out.read_bytes() == b"someone else's file" and server.requests == []


def test_the_default_check_is_the_files_git_blob_id(tmp_path):
    path = tmp_path / "archive.tar.gz"
    path.write_bytes(ARCHIVE)
    git = subprocess.run(["git", "hash-object", str(path)], capture_output=True, text=True)
    assert checksum_of(path, "git-blob") == git.stdout.strip()
    assert checksum_of(path) == SHA256
