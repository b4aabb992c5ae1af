"""Returns accumulated on a grid of cells: per cell the number of returns and their sum.

:class:`CellLayer` is one layer of :class:`~agents.policies.expert.lidar_map.LidarMap`.
A scan adds its returns in time proportional to their number: an open-addressing hash
table finds each return's cell, rows are kept in the order the cells were first seen, and
what is read (keys, counts, mean points) is sorted by cell key once after each change.
A scan's returns are summed per cell first, in point order, and each cell's scan sum is
then added to its total. A cell can be emptied (:meth:`CellLayer.erase`: the map forgets
what a later scan saw through); it is read as never seen until a return falls in it again.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from autopark_env.sorting import stable_argsort

__all__ = ["CellLayer", "cell_keys"]

_OFFSET = 1 << 21
"""Cell index offset: keys stay non-negative for |x|, |y| < 2^21 cells (100 km at 5 cm)."""
_SHIFT = 1 << 22


def cell_keys(xy: np.ndarray, resolution: float) -> np.ndarray:
    """Key (int64) of the cell of each point ``xy`` (n, 2) [m] on a grid of ``resolution``."""
    ij = np.floor(np.asarray(xy, dtype=float) / resolution).astype(np.int64) + _OFFSET
    return ij[:, 0] * _SHIFT + ij[:, 1]


_HASH_MUL1 = np.uint64(0xBF58476D1CE4E5B9)
_HASH_MUL2 = np.uint64(0x94D049BB133111EB)


@numba.njit(cache=True, inline="always")
def _slot(key, mask):
    """Home slot of a cell key in a table of ``mask + 1`` slots (splitmix64's mixer)."""
    z = np.uint64(key)
    z = (z ^ (z >> np.uint64(30))) * _HASH_MUL1
    z = (z ^ (z >> np.uint64(27))) * _HASH_MUL2
    z = z ^ (z >> np.uint64(31))
    return np.int64(z & np.uint64(mask))


@numba.njit(cache=True)
def _rehash(table, keys, n):  # pragma: no cover (compiled)
    """Fill the empty (all -1) ``table`` with the rows ``0 .. n - 1`` of ``keys``."""
    mask = table.shape[0] - 1
    for r in range(n):
        h = _slot(keys[r], mask)
        while table[h] >= 0:
            h = (h + 1) & mask
        table[h] = r


@numba.njit(cache=True)
def _accumulate(
    xy, bits, bit, resolution, table, keys, counts, sums, stamp, part, touched, n, scan
):  # pragma: no cover (compiled)
    """Add the points of ``xy`` (m, 2) with ``bit`` set in ``bits`` (m,), scan number
    ``scan``, to the cells; return the number of cells.

    Open addressing: ``table`` maps a cell key to its row (-1: empty slot). A scan's
    returns are summed per cell first, in point order, and each cell's scan sum is then
    added to its total (``counts`` and ``sums``; ``stamp``, ``part`` and ``touched`` are
    scratch rows).
    """
    mask = table.shape[0] - 1
    m = 0
    last_key = -1
    r = -1
    for p in range(xy.shape[0]):
        if bits[p] & bit == 0:
            continue
        x = xy[p, 0]
        y = xy[p, 1]
        key = (math.floor(x / resolution) + _OFFSET) * _SHIFT + (
            math.floor(y / resolution) + _OFFSET
        )
        if key != last_key:  # consecutive returns often share a cell
            last_key = key
            h = _slot(key, mask)
            while True:
                r = table[h]
                if r < 0:
                    r = n
                    n += 1
                    table[h] = r
                    keys[r] = key
                    counts[r] = 0.0
                    sums[r, 0] = 0.0
                    sums[r, 1] = 0.0
                    break
                if keys[r] == key:
                    break
                h = (h + 1) & mask
        if stamp[r] != scan:
            stamp[r] = scan
            part[r, 0] = 0.0
            part[r, 1] = 0.0
            part[r, 2] = 0.0
            touched[m] = r
            m += 1
        part[r, 0] += x
        part[r, 1] += y
        part[r, 2] += 1.0
    for t in range(m):
        r = touched[t]
        counts[r] += part[r, 2]
        sums[r, 0] += part[r, 0]
        sums[r, 1] += part[r, 1]
    return n


@numba.njit(cache=True)
def _erase(keys_to_erase, table, keys, counts, sums):  # pragma: no cover (compiled)
    """Empty the cells of ``keys_to_erase`` (absent keys are skipped); return how many."""
    mask = table.shape[0] - 1
    erased = 0
    for key in keys_to_erase:
        h = _slot(key, mask)
        while True:
            r = table[h]
            if r < 0:
                break
            if keys[r] == key:
                if counts[r] > 0.0:
                    erased += 1
                counts[r] = 0.0
                sums[r, 0] = 0.0
                sums[r, 1] = 0.0
                break
            h = (h + 1) & mask
    return erased


@numba.njit(cache=True)
def _merge_order(order, ordered_keys, keys, n):  # pragma: no cover (compiled)
    """The rows ``0 .. n - 1`` in key order and their keys: ``order`` (the first
    ``len(order)`` rows, sorted, with their ``ordered_keys``) merged with the rows seen
    since (cell keys are unique, so the order is)."""
    seen = order.shape[0]
    fresh = keys[seen:n]
    idx = stable_argsort(fresh)
    total = n
    out_order = np.empty(total, dtype=np.int64)
    out_keys = np.empty(total, dtype=np.int64)
    i = 0
    j = 0
    for t in range(total):
        if j < fresh.shape[0] and (i >= seen or fresh[idx[j]] < ordered_keys[i]):
            out_order[t] = seen + idx[j]
            out_keys[t] = fresh[idx[j]]
            j += 1
        else:
            out_order[t] = order[i]
            out_keys[t] = ordered_keys[i]
            i += 1
    return out_order, out_keys


@numba.njit(cache=True)
def _gather_view(order, ordered_keys, counts, sums):  # pragma: no cover (compiled)
    """Keys (m,), counts (m,) and mean points (m, 2) of the rows ``order`` with returns."""
    m = 0
    for t in range(order.shape[0]):
        if counts[order[t]] > 0.0:
            m += 1
    out_keys = np.empty(m, dtype=np.int64)
    out_counts = np.empty(m)
    points = np.empty((m, 2))
    k = 0
    for t in range(order.shape[0]):
        r = order[t]
        c = counts[r]
        if c > 0.0:
            out_keys[k] = ordered_keys[t]
            out_counts[k] = c
            points[k, 0] = sums[r, 0] / c
            points[k, 1] = sums[r, 1] / c
            k += 1
    return out_keys, out_counts, points


class CellLayer:
    """Cells of one layer: their keys, the number of returns in each, their coordinate sums.

    Rows are kept in the order the cells were first seen, found through a hash table, so
    adding a scan costs a constant per return. What the map reads is in the order of the
    cell keys (:attr:`keys`, :attr:`counts`, :meth:`points`), sorted once after each change.
    A cell's point is the mean of its returns, not its centre, so that a surface on a cell
    boundary is not moved by half a cell.
    """

    def __init__(self, capacity: int = 1024) -> None:
        self._n = 0
        self._scans = 0
        self._keys = np.zeros(capacity, dtype=np.int64)
        self._counts = np.zeros(capacity)
        self._sums = np.zeros((capacity, 2))
        self._stamp = np.full(capacity, -1, dtype=np.int64)
        self._part = np.zeros((capacity, 3))
        self._touched = np.zeros(capacity, dtype=np.int64)
        self._table = np.full(2 * capacity, -1, dtype=np.int64)
        self._sorted: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._order = np.zeros(0, dtype=np.int64)
        self._ordered_keys = np.zeros(0, dtype=np.int64)

    def add(
        self,
        xy: np.ndarray,
        resolution: float,
        bits: np.ndarray | None = None,
        bit: int = 1,
        count: int | None = None,
    ) -> None:
        """Add one scan's returns ``xy`` (m, 2) [m], world frame: those with ``bit`` set in
        ``bits`` (m,) uint8 (None: all); ``count`` is how many they are (None: ``m``, which
        bounds it), the room reserved for new cells."""
        xy = np.ascontiguousarray(xy, dtype=float).reshape(-1, 2)
        if bits is None:
            bits = np.full(len(xy), bit, dtype=np.uint8)
        count = len(xy) if count is None else int(count)
        if count == 0:
            return
        self._reserve(self._n + count)
        self._n = _accumulate(
            xy,
            bits,
            bit,
            float(resolution),
            self._table,
            self._keys,
            self._counts,
            self._sums,
            self._stamp,
            self._part,
            self._touched,
            self._n,
            self._scans,
        )
        self._scans += 1
        self._sorted = None

    def erase(self, keys: np.ndarray) -> int:
        """Empty the cells of ``keys`` (int64, as :func:`cell_keys`): they read as never
        seen until a return falls in them again. Returns how many were not empty."""
        keys = np.ascontiguousarray(keys, dtype=np.int64)
        if len(keys) == 0 or self._n == 0:
            return 0
        erased = _erase(keys, self._table, self._keys, self._counts, self._sums)
        if erased:
            self._sorted = None
        return int(erased)

    def _reserve(self, rows: int) -> None:
        """Room for ``rows`` cells, the hash table at most half full (capacities doubled)."""
        capacity = len(self._keys)
        if rows <= capacity:
            return
        while capacity < rows:
            capacity *= 2
        n = self._n
        for name, fill in (
            ("_keys", 0),
            ("_counts", 0.0),
            ("_sums", 0.0),
            ("_stamp", -1),
            ("_part", 0.0),
            ("_touched", 0),
        ):
            old = getattr(self, name)
            grown = np.full((capacity,) + old.shape[1:], fill, dtype=old.dtype)
            grown[:n] = old[:n]
            setattr(self, name, grown)
        self._table = np.full(2 * capacity, -1, dtype=np.int64)
        _rehash(self._table, self._keys, n)

    def _view(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Keys (m,), counts (m,) and mean points (m, 2) of the cells, in key order."""
        if self._sorted is None:
            order, keys = self._key_order()
            # Erased cells (:meth:`erase`, no returns) are left out.
            view = _gather_view(order, keys, self._counts, self._sums)
            for arr in view:
                arr.setflags(write=False)  # shared by every reader until the next scan
            self._sorted = view
        return self._sorted

    def _key_order(self) -> tuple[np.ndarray, np.ndarray]:
        """The rows in key order (m,) and their keys (m,): the last order with the cells
        seen since merged into it."""
        self._order, self._ordered_keys = _merge_order(
            self._order, self._ordered_keys, self._keys, self._n
        )
        return self._order, self._ordered_keys

    @property
    def keys(self) -> np.ndarray:
        """Cell keys, sorted, shape (m,) int64."""
        return self._view()[0]

    @property
    def counts(self) -> np.ndarray:
        """Returns in each cell, in key order, shape (m,) float."""
        return self._view()[1]

    def points(self) -> np.ndarray:
        """Mean position of the returns of each cell, in key order, shape (m, 2) [m]."""
        return self._view()[2]
