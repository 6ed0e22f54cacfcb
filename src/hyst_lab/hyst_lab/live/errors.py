"""LiveViewError: what the live view raises when it cannot start; no ROS."""

from __future__ import annotations


class LiveViewError(Exception):
    """The live view cannot start (a port in use, a bad topic or parameter); says which."""
