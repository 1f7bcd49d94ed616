"""Errors a user can act on.

Library code raises a subclass of `CscError` with one line that names the file, topic or
value at fault and what to do; the CLI prints that line and exits with status 1.
"""

from __future__ import annotations


class CscError(Exception):
    """Base of every user-facing error."""


class ConfigError(CscError):
    """A config file or value is invalid."""


class BagError(CscError):
    """A bag cannot be read: missing, truncated, corrupt or of an unknown layout."""


class MissingTopicError(BagError):
    """A required topic is absent from a bag."""


class MessageTypeError(BagError):
    """A topic carries a message type csc cannot use for its role."""


class VideoError(BagError):
    """A camera video beside a bag is missing, unreadable or shorter than its frame_info."""


class FrameDecodeError(CscError):
    """One image could not be decoded; callers skip and count it."""


class DetectorError(CscError):
    """A detector model (cfg, weights, class names) or an input image is unusable."""
