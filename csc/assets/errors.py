"""The assets' errors: what a user sees, and why a registry client could not deliver."""

from __future__ import annotations

from csc.errors import CscError


class AssetError(CscError):
    """An asset is missing from the cache, or its download or checksum failed."""


class PackageError(Exception):
    """Why a package could not be had: a short reason; for a required asset, what to do
    (REMEDY) and whether fetching again may help (RETRY)."""

    def __init__(self, reason: str, remedy: str = "", *, retry: bool = True) -> None:
        super().__init__(reason)
        self.reason = one_line(reason)
        self.remedy = remedy
        self.retry = retry


def one_line(text: str) -> str:
    """The last non-blank line of TEXT (a tool's output), stripped."""
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return lines[-1] if lines else "no output"
