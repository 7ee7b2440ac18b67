"""Point names as arrays: duplicate checks and joins at numpy speed.

A :class:`NameIndex` holds the names' string hashes sorted (one ``int64`` per name,
Python's own ``hash``, which ``str`` caches), so that finding repeated names and
looking names up in another set are sorts and ``searchsorted`` over integers, not a
dictionary built name by name. Every match the hashes suggest is confirmed by comparing
the strings themselves, and hashes that collide send the work to an exact sort of the
strings: the answers never depend on the hashes.

Hashes of ``str`` differ between processes (``PYTHONHASHSEED``): an index is never
pickled, it is rebuilt where it is used.

Examples
--------
>>> target = NameIndex.of(("b", "a", "c"))
>>> NameIndex.of(("a", "x", "c")).positions_in(target).tolist()
[1, -1, 2]
>>> NameIndex.of(("p", "q", "p", "q")).first_repeat()
(0, 2)
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_hash = hash  # the hash of a name (tests put a poor one here to force collisions)


def _objects(names: Sequence[str], index=None) -> np.ndarray:
    """``names`` (at ``index``) as an object array: compared exactly, as Python compares
    strings (a fixed-width numpy string array would drop trailing NUL characters)."""
    array = np.fromiter(names, dtype=object, count=len(names))
    return array if index is None else array[index]


@dataclass(frozen=True)
class NameIndex:
    """Names with their hashes in ascending order.

    Attributes
    ----------
    names : tuple of str
    hashes : ndarray of int64
        ``hash(names[order[k]])``, ascending.
    order : ndarray of intp
        The positions of the names in hash order.
    """

    names: tuple
    hashes: np.ndarray
    order: np.ndarray

    @classmethod
    def of(cls, names: Sequence[str]) -> NameIndex:
        """Index ``names`` (strings).

        Examples
        --------
        >>> NameIndex.of(("a", "b")).order.shape
        (2,)
        """
        names = tuple(names)
        hashes = np.fromiter(map(_hash, names), dtype=np.int64, count=len(names))
        order = np.argsort(hashes)
        return cls(names, hashes[order], order)

    def __len__(self) -> int:
        return len(self.names)

    def _collides(self) -> bool:
        """Two of the names share a hash (equal names, or a hash collision)."""
        return bool(len(self.hashes) > 1 and (self.hashes[1:] == self.hashes[:-1]).any())

    def first_repeat(self) -> tuple[int, int] | None:
        """``(earlier, later)``: the first position ``later`` whose name appeared before,
        at ``earlier`` (its first occurrence); None when the names are unique.

        Examples
        --------
        >>> NameIndex.of(("a", "b", "c", "b", "a")).first_repeat()
        (1, 3)
        """
        if not self._collides():
            return None
        # only names whose hash is shared can repeat: sort those by (name, position)
        same = self.hashes[1:] == self.hashes[:-1]
        shared = np.zeros(len(self.hashes), dtype=bool)
        shared[1:] |= same
        shared[:-1] |= same
        candidates = np.sort(self.order[shared])
        names = _objects(self.names, candidates)
        by_name = np.argsort(names, kind="stable")
        sorted_names = names[by_name]
        again = np.flatnonzero(sorted_names[1:] == sorted_names[:-1]) + 1
        if not len(again):
            return None  # hash collisions of distinct names
        later = int(candidates[by_name[again]].min())
        earlier = int(candidates[np.flatnonzero(names == self.names[later])[0]])
        return earlier, later

    def positions_in(self, table: NameIndex) -> np.ndarray:
        """For each name the position of the equal name in ``table`` (whose names are
        unique), or -1.

        Examples
        --------
        >>> NameIndex.of(("x", "y")).positions_in(NameIndex.of(("y",))).tolist()
        [-1, 0]
        """
        found = np.full(len(self), -1, dtype=np.intp)
        if not len(self) or not len(table):
            return found
        if self._collides() or table._collides():
            return _exact_positions(self.names, table.names)
        if np.array_equal(self.hashes, table.hashes):  # the same names, in any order
            found[self.order] = table.order
        else:  # both in hash order: the queries are sorted, searchsorted walks the table once
            at = np.minimum(np.searchsorted(table.hashes, self.hashes), len(table) - 1)
            hit = table.hashes[at] == self.hashes
            found[self.order[hit]] = table.order[at[hit]]
        if not self._same_names(table, found):
            return _exact_positions(self.names, table.names)  # equal hashes, other names
        return found

    def _same_names(self, table: NameIndex, found: np.ndarray) -> bool:
        """Each name equals the name of ``table`` at ``found`` (where not -1)."""
        if len(self) == len(table) and np.array_equal(found, np.arange(len(self))):
            return self.names == table.names  # the same names in the same order: no gathers
        mine = np.flatnonzero(found >= 0)
        return bool((_objects(self.names, mine) == _objects(table.names, found[mine])).all())

    def position(self, name: str) -> int:
        """The position of ``name``, or -1.

        Examples
        --------
        >>> NameIndex.of(("a", "b")).position("b")
        1
        """
        key = _hash(name)
        first = int(np.searchsorted(self.hashes, key))
        last = int(np.searchsorted(self.hashes, key, side="right"))
        return next((int(i) for i in self.order[first:last] if self.names[i] == name), -1)


def _exact_positions(names: Sequence[str], table: Sequence[str]) -> np.ndarray:
    """:meth:`NameIndex.positions_in` by sorting the strings themselves (slower; used
    when hashes collide)."""
    keys, values = _objects(names), _objects(table)
    order = np.argsort(values, kind="stable")
    ordered = values[order]
    at = np.minimum(np.searchsorted(ordered, keys), len(table) - 1)
    return np.where(ordered[at] == keys, order[at], -1).astype(np.intp)
