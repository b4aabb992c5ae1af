"""A stable argsort for the compiled kernels.

``np.argsort(keys, kind="mergesort")`` inside a numba kernel costs about 12 s of compile
time on a cold cache (numba's generic merge sort, plus its string handling of ``kind``),
and every kernel that sorts paid it on a fresh checkout and in every fresh CI run. This
bottom-up merge sort compiles in well under a second. Any two stable sorts give the same
permutation, so replacing one by the other changes no result.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["stable_argsort"]

_RUN = 16
"""Runs this long are insertion-sorted before merging."""


@numba.njit(cache=True, nogil=True)
def stable_argsort(keys):
    """Indices that sort the 1-D ``keys`` ascending; equal keys keep their input order.

    The keys must not hold NaN (every caller sorts finite coordinates, distances or
    integer keys): NaN compares neither less nor greater and would break the order.
    """  # pragma: no cover (compiled)
    n = keys.shape[0]
    idx = np.empty(n, dtype=np.int64)
    for i in range(n):
        idx[i] = i
    for lo in range(0, n, _RUN):
        hi = min(lo + _RUN, n)
        for a in range(lo + 1, hi):
            cur = idx[a]
            key = keys[cur]
            b = a
            while b > lo and key < keys[idx[b - 1]]:
                idx[b] = idx[b - 1]
                b -= 1
            idx[b] = cur
    buf = np.empty(n, dtype=np.int64)
    width = _RUN
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i, j, o = lo, mid, lo
            while i < mid and j < hi:
                # Take from the right run only when strictly less: stable.
                if keys[idx[j]] < keys[idx[i]]:
                    buf[o] = idx[j]
                    j += 1
                else:
                    buf[o] = idx[i]
                    i += 1
                o += 1
            while i < mid:
                buf[o] = idx[i]
                i += 1
                o += 1
            while j < hi:
                buf[o] = idx[j]
                j += 1
                o += 1
        idx, buf = buf, idx
        width *= 2
    return idx
