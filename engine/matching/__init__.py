"""Common-point matching: which source point corresponds to which target point.

Every matcher returns a :class:`Pairing`, which records for each pair how it
was found and lists the points left unmatched on both sides.
"""
from .by_name import match_by_name
from .pairing import Pairing

__all__ = ["Pairing", "match_by_name"]
