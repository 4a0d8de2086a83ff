"""``python -m explore.maps.download``: fetch HouseExpo's ``json.tar.gz`` to where ``env=houseexpo``
looks for it.

The archive comes from HouseExpo's public repository (:data:`HOUSEEXPO_ARCHIVE_URL`, about
24 MB) and lands at ``--out``, by default ``$EXPLORE_HOUSEEXPO`` or ``data/houseexpo/json.tar.gz``
(the path ``configs/env/houseexpo.yaml`` reads, relative to the directory ``train.py`` runs in).

The download streams into ``<out>.part`` beside the target, with a progress bar; a rerun after an
interruption resumes it (an HTTP ``Range`` request for the missing tail; a server that ignores the
range sends the whole file again). The finished file is checked against its expected checksum
and only then renamed to ``<out>`` (an atomic rename on one file system), so ``<out>`` never
holds a partial or unverified archive; a file whose checksum differs is moved aside to
``<out>.bad`` and the command fails naming both checksums.

The default check is the archive's git blob id in HouseExpo's repository
(:data:`HOUSEEXPO_BLOB`: SHA-1 of ``b"blob <size>\\0"`` and the content, what ``git hash-object``
prints), so the official file verifies by the repository's own content address. ``--url`` with
``--sha256`` serves mirrors.
"""

import argparse
import hashlib
import http.client
import os
import sys
import urllib.error
import urllib.request
from pathlib import Path

from tqdm.auto import tqdm

from explore.maps.houseexpo import HOUSEEXPO_PATH_VARIABLE

HOUSEEXPO_ARCHIVE_URL = (
    "https://raw.githubusercontent.com/TeaganLi/HouseExpo/"
    "45e2b2505f6ea1fe49c0203f14efb7ce20b94e7c/HouseExpo/json.tar.gz"
)
"""HouseExpo's ``json.tar.gz`` in its public GitHub repository (``HouseExpo/json.tar.gz`` at
the latest commit of ``master``)."""

HOUSEEXPO_BLOB = "594e09629b7d738f4000bd7e42fffb8c5ef975f9"
"""The git blob id of ``HouseExpo/json.tar.gz`` at that commit (``git ls-tree`` of it)."""

DEFAULT_PATH = Path("data/houseexpo/json.tar.gz")
"""Where ``configs/env/houseexpo.yaml`` looks when ``$EXPLORE_HOUSEEXPO`` is not set."""

_CHUNK_BYTES = 1 << 20
_TIMEOUT_S = 60


#: checksum kinds: ``sha256`` of the content, or ``git-blob`` (``git hash-object``'s id)
CHECKSUMS = ("sha256", "git-blob")


class ChecksumError(ValueError):
    """A downloaded file whose checksum is not the expected one."""


def checksum_of(path: Path, kind: str = "sha256") -> str:
    """Hex checksum of the file at ``path``: its SHA-256, or its git blob id (SHA-1 over
    ``b"blob <size>\\0"`` and the content)."""
    if kind == "sha256":
        digest = hashlib.sha256()
    else:
        digest = hashlib.sha1(usedforsecurity=False)
        digest.update(f"blob {path.stat().st_size}\0".encode())
    with path.open("rb") as file:
        for chunk in iter(lambda: file.read(_CHUNK_BYTES), b""):
            digest.update(chunk)
    return digest.hexdigest()


def default_out() -> Path:
    """``$EXPLORE_HOUSEEXPO`` if set, else :data:`DEFAULT_PATH`."""
    return Path(os.environ.get(HOUSEEXPO_PATH_VARIABLE) or DEFAULT_PATH)


def _fetch(url: str, part: Path) -> None:
    """Append to ``part`` what it lacks of ``url`` (all of it when ``part`` is absent or the
    server ignores the range), with a progress bar."""
    have = part.stat().st_size if part.exists() else 0
    request = urllib.request.Request(url, headers={"User-Agent": "explore-download"})
    if have:
        request.add_header("Range", f"bytes={have}-")
    try:
        response = urllib.request.urlopen(request, timeout=_TIMEOUT_S)
    except urllib.error.HTTPError as error:
        if error.code == 416 and have:  # the range starts at the end: nothing is missing
            return
        raise
    with response:
        resumed = response.status == 206
        if not resumed:
            have = 0
        length = response.headers.get("Content-Length")
        total = have + int(length) if length is not None else None
        with (
            part.open("ab" if resumed else "wb") as file,
            tqdm(
                total=total,
                initial=have,
                unit="B",
                unit_scale=True,
                unit_divisor=1024,
                desc=part.name.removesuffix(".part"),
            ) as progress,
        ):
            for chunk in iter(lambda: response.read(_CHUNK_BYTES), b""):
                file.write(chunk)
                progress.update(len(chunk))
            if total is not None and progress.n < total:
                raise http.client.IncompleteRead(b"", total - progress.n)


def download(url: str, out: Path, expected: str, kind: str = "sha256") -> Path:
    """Download ``url`` to ``out`` through ``<out>.part`` (resumed if present), verify its
    checksum (``kind`` of :data:`CHECKSUMS`, hex ``expected``) and rename it to ``out``.

    Returns:
        ``out``.

    Raises:
        ChecksumError: the download's checksum is not ``expected`` (it is kept at
            ``<out>.bad``), or ``out`` already exists with another checksum.
        OSError, http.client.HTTPException: the server could not be reached or the
            connection broke; ``<out>.part`` keeps what arrived and a rerun resumes.
    """
    expected = expected.lower()
    if out.exists():
        found = checksum_of(out, kind)
        if found != expected:
            raise ChecksumError(
                f"{out} already exists with {kind} {found}, not {expected}: remove it to "
                f"download again"
            )
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(out.name + ".part")
    _fetch(url, part)
    found = checksum_of(part, kind)
    if found != expected:
        bad = out.with_name(out.name + ".bad")
        os.replace(part, bad)
        raise ChecksumError(
            f"the download from {url} has {kind} {found}, not the expected {expected}; "
            f"kept it at {bad}, nothing written to {out}"
        )
    os.replace(part, out)
    return out


def _where_it_is_read(out: Path) -> str:
    """How ``env=houseexpo`` finds ``out``."""
    if os.environ.get(HOUSEEXPO_PATH_VARIABLE):
        return f"env=houseexpo reads it through ${HOUSEEXPO_PATH_VARIABLE}"
    if out == DEFAULT_PATH:
        return "env=houseexpo reads it from there when run from this directory"
    return f"for env=houseexpo, export {HOUSEEXPO_PATH_VARIABLE}={out.resolve()}"


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0].strip("`"))
    parser.add_argument("--url", default=HOUSEEXPO_ARCHIVE_URL, help="archive URL (a mirror)")
    parser.add_argument(
        "--sha256", default=None, help="expected SHA-256, hex (default: check the git blob id)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"target file (default: ${HOUSEEXPO_PATH_VARIABLE} or {DEFAULT_PATH})",
    )
    args = parser.parse_args(argv)
    out = args.out or default_out()
    try:
        if args.sha256 is None:
            download(args.url, out, HOUSEEXPO_BLOB, "git-blob")
        else:
            download(args.url, out, args.sha256)
    except ChecksumError as error:
        sys.exit(f"error: {error}")
    except (OSError, http.client.HTTPException) as error:  # URLError is an OSError
        sys.exit(f"error: the download from {args.url} failed ({error!r}); rerun to resume")
    print(f"HouseExpo maps at {out} (checksum verified); {_where_it_is_read(out)}")
    return out


if __name__ == "__main__":
    main()
