"""Bag errors."""
from __future__ import annotations


class BagError(Exception):
    """A bag cannot be written, read or recovered; the message names the path or topic."""
