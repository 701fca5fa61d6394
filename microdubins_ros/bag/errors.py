"""The one exception the bag layer raises for bad input, so commands can print one line."""
from __future__ import annotations


class BagError(ValueError):
    """A bag that cannot be read, written or found; the message is one line for the user."""
