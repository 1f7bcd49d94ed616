"""The error extraction raises itself (bag errors come from csc.bags)."""

from __future__ import annotations

from csc.errors import CscError


class ExtractError(CscError):
    """The output cannot be written, or the drives given cannot be extracted together."""
