"""``python -m explore.maps.download``: fetch HouseExpo's ``json.tar.gz`` to where ``env=houseexpo``
looks for it.

The archive comes from HouseExpo's public repository (:data:`HOUSEEXPO_ARCHIVE_URL`, about
24 MB) and lands at ``--out``, by default ``$EXPLORE_HOUSEEXPO`` or ``data/houseexpo/json.tar.gz``
(the path ``configs/env/houseexpo.yaml`` reads, relative to the directory ``train.py`` runs in).

The download streams into ``<out>.part`` beside the target, with a progress bar; a rerun after an
interruption resumes it (an HTTP ``Range`` request for the missing tail; a server that ignores the
range sends the whole file again). The finished file is checked against ``--sha256`` and only
then renamed to ``<out>`` (an atomic rename on one file system), so ``<out>`` never holds a
partial or unverified archive; a file whose checksum differs is moved aside to ``<out>.bad`` and
the command fails naming both checksums. ``--url`` and ``--sha256`` serve mirrors.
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

HOUSEEXPO_SHA256 = "b7b2bc5ccb148c0cb617eaedcecd78b274102451deac319a584c25cb3144e56a"
"""SHA-256 of the ``json.tar.gz`` the shipped id lists and tests were made with."""

DEFAULT_PATH = Path("data/houseexpo/json.tar.gz")
"""Where ``configs/env/houseexpo.yaml`` looks when ``$EXPLORE_HOUSEEXPO`` is not set."""

_CHUNK_BYTES = 1 << 20
_TIMEOUT_S = 60


class ChecksumError(ValueError):
    """A downloaded file whose SHA-256 is not the expected one."""


def sha256_of(path: Path) -> str:
    """Hex SHA-256 of the file at ``path``."""
    digest = hashlib.sha256()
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


def download(url: str, out: Path, sha256: str) -> Path:
    """Download ``url`` to ``out`` through ``<out>.part`` (resumed if present), verify its
    SHA-256 and rename it to ``out``.

    Returns:
        ``out``.

    Raises:
        ChecksumError: the download's checksum is not ``sha256`` (it is kept at
            ``<out>.bad``), or ``out`` already exists with another checksum.
        OSError, http.client.HTTPException: the server could not be reached or the
            connection broke; ``<out>.part`` keeps what arrived and a rerun resumes.
    """
    sha256 = sha256.lower()
    if out.exists():
        found = sha256_of(out)
        if found != sha256:
            raise ChecksumError(
                f"{out} already exists with SHA-256 {found}, not {sha256}: remove it to "
                f"download again, or pass --sha256 {found} to accept it"
            )
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(out.name + ".part")
    _fetch(url, part)
    found = sha256_of(part)
    if found != sha256:
        bad = out.with_name(out.name + ".bad")
        os.replace(part, bad)
        raise ChecksumError(
            f"the download from {url} has SHA-256 {found}, not the expected {sha256}; "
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
    parser.add_argument("--sha256", default=HOUSEEXPO_SHA256, help="expected SHA-256, hex")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"target file (default: ${HOUSEEXPO_PATH_VARIABLE} or {DEFAULT_PATH})",
    )
    args = parser.parse_args(argv)
    out = args.out or default_out()
    try:
        download(args.url, out, args.sha256)
    except ChecksumError as error:
        sys.exit(f"error: {error}")
    except (OSError, http.client.HTTPException) as error:  # URLError is an OSError
        sys.exit(f"error: the download from {args.url} failed ({error!r}); rerun to resume")
    print(f"HouseExpo maps at {out} (SHA-256 verified); {_where_it_is_read(out)}")
    return out


if __name__ == "__main__":
    main()
