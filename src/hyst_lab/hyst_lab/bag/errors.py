"""BagError: what the bag layer raises when a bag cannot be written or read."""

from __future__ import annotations


class BagError(Exception):
    """A bag could not be written or read; the message names the path and the problem."""
