"""The Debian client: `apt-get download` a package (no install) and read members from it."""

from __future__ import annotations

import io
import shutil
import subprocess
import tarfile
from pathlib import Path

from csc.assets.catalogue import Source
from csc.assets.errors import PackageError, one_line

TOOL_TIMEOUT_S = 600  # apt-get, dpkg-deb


def _run(cmd: list[str], cwd: Path | None = None) -> subprocess.CompletedProcess[bytes]:
    try:
        return subprocess.run(
            cmd, cwd=cwd, capture_output=True, check=False, timeout=TOOL_TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        raise PackageError(f"`{' '.join(cmd)}` took over {TOOL_TIMEOUT_S} s") from None
    except OSError as err:
        raise PackageError(f"`{cmd[0]}` could not run ({err.strerror or err})") from None


def check_tools() -> None:
    """Raise a PackageError if apt-get or dpkg-deb is not on PATH."""
    if shutil.which("apt-get") is None:
        raise PackageError("no Debian package manager", "it needs apt-get and dpkg-deb")
    if shutil.which("dpkg-deb") is None:
        raise PackageError("no dpkg-deb to unpack the Debian package")


def download(source: Source, into: Path) -> Path:
    """`apt-get download` SOURCE into INTO (updating the package lists once if it fails)."""
    cmd = ["apt-get", "download", source.package]
    done = _run(cmd, into)
    if done.returncode != 0:  # stale or absent package lists: update once, retry
        _run(["apt-get", "update", "-qq"])
        done = _run(cmd, into)
    found = sorted(into.glob(f"{source.package}_*.deb"))
    if done.returncode != 0 or not found:
        last = one_line((done.stderr or done.stdout).decode(errors="replace"))
        raise PackageError(f"`{' '.join(cmd)}` failed: {last}")
    return found[0]


def read_members(archive: Path, members: list[str]) -> dict[str, bytes]:
    """Read MEMBERS out of a .deb (its data tar, through `dpkg-deb --fsys-tarfile`)."""
    done = _run(["dpkg-deb", "--fsys-tarfile", str(archive)])
    if done.returncode != 0:
        last = one_line(done.stderr.decode(errors="replace"))
        raise PackageError(f"`dpkg-deb --fsys-tarfile {archive.name}` failed: {last}")
    out: dict[str, bytes] = {}
    try:
        with tarfile.open(fileobj=io.BytesIO(done.stdout)) as tf:
            for member in members:
                fobj = tf.extractfile(member)
                if fobj is None:
                    raise KeyError(member)
                out[member] = fobj.read()
    except (KeyError, OSError, tarfile.TarError) as err:
        raise PackageError(f"{archive.name}: no readable {err} inside") from None
    return out
