"""Reeds-Shepp paths: shortest curves of bounded curvature, forward and reverse allowed.

Reeds and Shepp (1990) showed the shortest path between two poses is one of 48 words of
at most five arcs (L, R at the minimum radius) and straights (S), with at most two cusps.
They come in the families CSC, CCC, CCCC, CCSC and CCSCC; each family has one or two base
formulas in normalised coordinates (radius 1, start at the origin heading +x), and the
other words follow from three symmetries of the problem:

* time flip  (x, y, phi) -> (-x, y, -phi): drive the word in the other gear (lengths negate);
* reflection (x, y, phi) -> (x, -y, -phi): swap L and R;
* backwards  (x, y, phi) -> (x cos phi + y sin phi, x sin phi - y cos phi, phi): the word
  read in reverse order (for the asymmetric families CCC and CCSC).

The formula numbers below are those of the paper, section 8; where the printed formula is
wrong (8.3/8.4 and 8.11 carry typos, as later implementations note) the corrected form is
used. Every candidate is re-integrated and dropped unless it reaches the goal to 1e-6, so a
numerical slip can cost optimality but never give a wrong path;
``tests/planners/test_reeds_shepp.py`` checks that none is dropped.

Lengths are signed: positive drives forward, negative in reverse. The candidate generator
is compiled with numba so that Hybrid A* can use :func:`reeds_shepp_length` as a heuristic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from autopark_env.geometry import wrap_angle

__all__ = [
    "ReedsSheppPath",
    "reeds_shepp_paths",
    "reeds_shepp_shortest",
    "reeds_shepp_length",
    "sample_segments",
]

WORDS: tuple[str, ...] = (
    "LRL", "RLR", "LRLR", "RLRL", "LRSL", "RLSR", "LSRL", "RSLR", "LRSR",
    "RLSL", "RSRL", "LSLR", "LSR", "RSL", "LSL", "RSR", "LRSLR", "RLSRL",
)  # fmt: skip
"""Segment letters of the word ids the generator emits."""

_ZERO = 1e-10
_HALF_PI = 0.5 * math.pi


@njit(cache=True)
def _mod2pi(a):
    """Wrap to (-pi, pi]."""
    v = np.fmod(a, 2.0 * math.pi)
    if v < -math.pi:
        v += 2.0 * math.pi
    elif v > math.pi:
        v -= 2.0 * math.pi
    return v


@njit(cache=True)
def _tau_omega(u, v, xi, eta, phi):
    delta = _mod2pi(u - v)
    a = math.sin(u) - math.sin(delta)
    b = math.cos(u) - math.cos(delta) - 1.0
    t1 = math.atan2(eta * a - xi * b, xi * a + eta * b)
    t2 = 2.0 * (math.cos(delta) - math.cos(v) - math.cos(u)) + 3.0
    tau = _mod2pi(t1 + math.pi) if t2 < 0.0 else _mod2pi(t1)
    omega = _mod2pi(tau - u + v - phi)
    return tau, omega


# Base formulas: each returns (ok, t, u, v) for one word starting with a forward left arc.
@njit(cache=True)
def _lp_sp_lp(x, y, phi):  # 8.1
    xi = x - math.sin(phi)
    eta = y - 1.0 + math.cos(phi)
    u = math.hypot(xi, eta)
    t = math.atan2(eta, xi)
    if t >= -_ZERO:
        v = _mod2pi(phi - t)
        if v >= -_ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lp_sp_rp(x, y, phi):  # 8.2
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    u1 = xi * xi + eta * eta
    if u1 >= 4.0:
        t1 = math.atan2(eta, xi)
        u = math.sqrt(u1 - 4.0)
        t = _mod2pi(t1 + math.atan2(2.0, u))
        v = _mod2pi(t - phi)
        if t >= -_ZERO and v >= -_ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lp_rm_l(x, y, phi):  # 8.3 / 8.4 (corrected)
    xi = x - math.sin(phi)
    eta = y - 1.0 + math.cos(phi)
    u1 = math.hypot(xi, eta)
    if u1 <= 4.0:
        theta = math.atan2(eta, xi)
        u = -2.0 * math.asin(0.25 * u1)
        t = _mod2pi(theta + 0.5 * u + math.pi)
        v = _mod2pi(phi - t + u)
        if t >= -_ZERO and u <= _ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lp_rup_lum_rm(x, y, phi):  # 8.7
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho = 0.25 * (2.0 + math.hypot(xi, eta))
    if rho <= 1.0:
        u = math.acos(rho)
        t, v = _tau_omega(u, -u, xi, eta, phi)
        if t >= -_ZERO and v <= _ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lp_rum_lum_rp(x, y, phi):  # 8.8
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho = (20.0 - xi * xi - eta * eta) / 16.0
    if 0.0 <= rho <= 1.0:
        u = -math.acos(rho)
        if u >= -_HALF_PI:
            t, v = _tau_omega(u, u, xi, eta, phi)
            if t >= -_ZERO and v >= -_ZERO:
                return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lp_rm_sm_lm(x, y, phi):  # 8.9
    xi = x - math.sin(phi)
    eta = y - 1.0 + math.cos(phi)
    rho = math.hypot(xi, eta)
    if rho >= 2.0:
        theta = math.atan2(eta, xi)
        r = math.sqrt(rho * rho - 4.0)
        u = 2.0 - r
        t = _mod2pi(theta + math.atan2(r, -2.0))
        v = _mod2pi(phi - _HALF_PI - t)
        if t >= -_ZERO and u <= _ZERO and v <= _ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lp_rm_sm_rm(x, y, phi):  # 8.10
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho = math.hypot(-eta, xi)
    if rho >= 2.0:
        t = math.atan2(xi, -eta)
        u = 2.0 - rho
        v = _mod2pi(t + _HALF_PI - phi)
        if t >= -_ZERO and u <= _ZERO and v <= _ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lp_rm_s_lm_rp(x, y, phi):  # 8.11 (corrected)
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho = math.hypot(xi, eta)
    if rho >= 2.0:
        u = 4.0 - math.sqrt(rho * rho - 4.0)
        if u <= _ZERO:
            t = _mod2pi(math.atan2((4.0 - u) * xi - 2.0 * eta, -2.0 * xi + (u - 4.0) * eta))
            v = _mod2pi(t - phi)
            if t >= -_ZERO and v >= -_ZERO:
                return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _put(words, lens, n, word, a, b, c, d, e):
    words[n] = word
    lens[n, 0] = a
    lens[n, 1] = b
    lens[n, 2] = c
    lens[n, 3] = d
    lens[n, 4] = e
    return n + 1


@njit(cache=True)
def _candidates(x, y, phi, words, lens):
    """All candidate words for the normalised goal (x, y, phi); returns how many were written.

    ``words`` (>= 68,) int64 receives word ids (see WORDS), ``lens`` (>= 68, 5) the signed
    segment lengths [radius units], zero-padded.
    """
    n = 0
    hp = _HALF_PI
    # The four images of the goal under time flip / reflection, with the sign of the
    # lengths (time flip) and whether L and R swap (reflection, odd word id).
    xs = (x, -x, x, -x)
    ys = (y, y, -y, -y)
    ps = (phi, -phi, -phi, phi)
    sg = (1.0, -1.0, 1.0, -1.0)
    rf = (0, 0, 1, 1)
    cp = math.cos(phi)
    sp = math.sin(phi)
    xb = x * cp + y * sp
    yb = x * sp - y * cp
    xbs = (xb, -xb, xb, -xb)
    ybs = (yb, yb, -yb, -yb)
    for k in range(4):
        X, Y, P, s, r = xs[k], ys[k], ps[k], sg[k], rf[k]
        # CSC
        ok, t, u, v = _lp_sp_lp(X, Y, P)
        if ok:
            n = _put(words, lens, n, 14 + r, s * t, s * u, s * v, 0.0, 0.0)
        ok, t, u, v = _lp_sp_rp(X, Y, P)
        if ok:
            n = _put(words, lens, n, 12 + r, s * t, s * u, s * v, 0.0, 0.0)
        # CCC, and read backwards
        ok, t, u, v = _lp_rm_l(X, Y, P)
        if ok:
            n = _put(words, lens, n, 0 + r, s * t, s * u, s * v, 0.0, 0.0)
        ok, t, u, v = _lp_rm_l(xbs[k], ybs[k], P)
        if ok:
            n = _put(words, lens, n, 0 + r, s * v, s * u, s * t, 0.0, 0.0)
        # CCCC
        ok, t, u, v = _lp_rup_lum_rm(X, Y, P)
        if ok:
            n = _put(words, lens, n, 2 + r, s * t, s * u, -s * u, s * v, 0.0)
        ok, t, u, v = _lp_rum_lum_rp(X, Y, P)
        if ok:
            n = _put(words, lens, n, 2 + r, s * t, s * u, s * u, s * v, 0.0)
        # CCSC, and read backwards
        ok, t, u, v = _lp_rm_sm_lm(X, Y, P)
        if ok:
            n = _put(words, lens, n, 4 + r, s * t, -s * hp, s * u, s * v, 0.0)
        ok, t, u, v = _lp_rm_sm_rm(X, Y, P)
        if ok:
            n = _put(words, lens, n, 8 + r, s * t, -s * hp, s * u, s * v, 0.0)
        ok, t, u, v = _lp_rm_sm_lm(xbs[k], ybs[k], P)
        if ok:
            n = _put(words, lens, n, 6 + r, s * v, s * u, -s * hp, s * t, 0.0)
        ok, t, u, v = _lp_rm_sm_rm(xbs[k], ybs[k], P)
        if ok:
            n = _put(words, lens, n, 10 + r, s * v, s * u, -s * hp, s * t, 0.0)
        # CCSCC
        ok, t, u, v = _lp_rm_s_lm_rp(X, Y, P)
        if ok:
            n = _put(words, lens, n, 16 + r, s * t, -s * hp, s * u, -s * hp, s * v)
    return n


# Letter codes of each word, for the compiled integrator: 1 = L, 0 = S, -1 = R, 9 = none.
WORD_CODES = np.full((len(WORDS), 5), 9, dtype=np.int64)
for _i, _w in enumerate(WORDS):
    for _j, _ch in enumerate(_w):
        WORD_CODES[_i, _j] = {"L": 1, "S": 0, "R": -1}[_ch]


@njit(cache=True)
def _end_of(codes, lens):
    """Integrate one normalised word from the origin: its end (x, y, phi)."""
    x = 0.0
    y = 0.0
    p = 0.0
    for j in range(5):
        c = codes[j]
        if c == 9:
            break
        d = lens[j]
        if c == 0:
            x += d * math.cos(p)
            y += d * math.sin(p)
        else:
            q = p + c * d
            x += c * (math.sin(q) - math.sin(p))
            y -= c * (math.cos(q) - math.cos(p))
            p = q
    return x, y, p


@njit(cache=True)
def _valid_candidates(x, y, phi, codes):
    words = np.empty(68, dtype=np.int64)
    lens = np.zeros((68, 5))
    n = _candidates(x, y, phi, words, lens)
    keep = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        ex, ey, ep = _end_of(codes[words[i]], lens[i])
        if abs(ex - x) < 1e-6 and abs(ey - y) < 1e-6 and abs(_mod2pi(ep - phi)) < 1e-6:
            keep[i] = True
    return words[:n][keep], lens[:n][keep], n


@njit(cache=True)
def _normalise(sx, sy, syaw, gx, gy, gyaw, radius):
    dx = gx - sx
    dy = gy - sy
    c = math.cos(syaw)
    s = math.sin(syaw)
    return (c * dx + s * dy) / radius, (-s * dx + c * dy) / radius, _mod2pi(gyaw - syaw)


@njit(cache=True)
def _shortest_length(sx, sy, syaw, gx, gy, gyaw, radius, codes):
    x, y, phi = _normalise(sx, sy, syaw, gx, gy, gyaw, radius)
    words, lens, _ = _valid_candidates(x, y, phi, codes)
    best = np.inf
    for i in range(words.shape[0]):
        total = 0.0
        for j in range(5):
            total += abs(lens[i, j])
        best = min(best, total)
    return best * radius


@njit(cache=True)
def lengths_to(poses, gx, gy, gyaw, radius, codes, out):
    """Shortest Reeds-Shepp length [m] from each of ``poses`` (M, 3) to ``(gx, gy, gyaw)``
    with turning ``radius`` [m], written into ``out`` (M,); ``codes`` is :data:`WORD_CODES`."""
    for m in range(poses.shape[0]):
        out[m] = _shortest_length(
            poses[m, 0], poses[m, 1], poses[m, 2], gx, gy, gyaw, radius, codes
        )


@dataclass(frozen=True)
class ReedsSheppPath:
    """One Reeds-Shepp word in metres.

    ``segments`` is a tuple of ``(letter, signed length [m])`` with letter ``'L'`` (left
    at ``radius``), ``'S'`` or ``'R'``; a positive length drives forward.
    """

    segments: tuple[tuple[str, float], ...]
    radius: float

    @property
    def length(self) -> float:
        """Total path length [m]."""
        return float(sum(abs(d) for _, d in self.segments))

    @property
    def word(self) -> str:
        return "".join(ch for ch, _ in self.segments)

    @property
    def cusps(self) -> int:
        """Changes of gear along the path (zero-length segments skipped)."""
        signs = [np.sign(d) for _, d in self.segments if abs(d) > 1e-9]
        return int(sum(a != b for a, b in zip(signs, signs[1:], strict=False)))

    def sample(self, start, step: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
        """Poses (N, 3) spaced at most ``step`` [m] from ``start``, and gears (N,) of +-1."""
        return sample_segments(start, self.segments, self.radius, step)


def sample_segments(start, segments, radius: float, step: float = 0.1):
    """Poses along a sequence of ``(letter, signed length [m])`` arcs and straights.

    Returns ``poses`` (N, 3) [m, m, rad] starting with ``start`` and ending exactly at the
    end of the last segment, spaced at most ``step`` along the path, and ``directions``
    (N,) with the gear (+1 / -1) that drives *into* each pose (the first pose takes the
    gear of the first segment). A gear change therefore shows as consecutive poses with
    different directions, at the cusp pose.
    """
    if not step > 0:
        raise ValueError(f"step must be > 0, got {step}")
    x, y, yaw = (float(v) for v in start)
    out_p = [np.array([[x, y, yaw]])]
    out_d = []
    first_dir = None
    for letter, length in segments:
        if abs(length) < 1e-12:
            continue
        gear = 1 if length > 0 else -1
        if first_dir is None:
            first_dir = gear
        n = max(1, math.ceil(abs(length) / step - 1e-9))
        s = np.linspace(0.0, length, n + 1)[1:]
        if letter == "S":
            px = x + s * math.cos(yaw)
            py = y + s * math.sin(yaw)
            pyaw = np.full_like(s, yaw)
        else:
            k = 1.0 if letter == "L" else -1.0
            pyaw = yaw + k * s / radius
            px = x + k * radius * (np.sin(pyaw) - math.sin(yaw))
            py = y - k * radius * (np.cos(pyaw) - math.cos(yaw))
        out_p.append(np.column_stack([px, py, pyaw]))
        out_d.append(np.full(n, gear, dtype=int))
        x, y, yaw = float(px[-1]), float(py[-1]), float(pyaw[-1])
    poses = np.concatenate(out_p, axis=0)
    poses[:, 2] = wrap_angle(poses[:, 2])
    dirs = np.concatenate([[first_dir if first_dir is not None else 1]] + out_d).astype(int)
    return poses, dirs


def _check_inputs(start, goal, radius):
    s = np.asarray(start, dtype=float)
    g = np.asarray(goal, dtype=float)
    if s.shape != (3,) or g.shape != (3,):
        raise ValueError(f"start and goal must have shape (3,), got {s.shape} and {g.shape}")
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(g))):
        raise ValueError("start and goal must be finite")
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a finite number > 0, got {radius}")
    return s, g


def reeds_shepp_paths(start, goal, radius: float) -> list[ReedsSheppPath]:
    """Every valid Reeds-Shepp word from ``start`` to ``goal`` (poses (3,)), shortest first.

    ``radius`` is the minimum turning radius [m] of the rear-axle centre.
    """
    s, g = _check_inputs(start, goal, radius)
    x, y, phi = _normalise(s[0], s[1], s[2], g[0], g[1], g[2], float(radius))
    words, lens, _ = _valid_candidates(x, y, phi, WORD_CODES)
    paths = []
    seen = set()
    for w, ls in zip(words, lens, strict=True):
        letters = WORDS[int(w)]
        segs = tuple((ch, float(d) * radius) for ch, d in zip(letters, ls, strict=False))
        key = tuple((ch, round(d, 9)) for ch, d in segs if abs(d) > 1e-9)
        if key in seen:
            continue
        seen.add(key)
        paths.append(ReedsSheppPath(segs, float(radius)))
    paths.sort(key=lambda p: (p.length, p.cusps))
    return paths


def reeds_shepp_shortest(start, goal, radius: float) -> ReedsSheppPath | None:
    """The shortest Reeds-Shepp path, or None (never expected: some word always exists)."""
    paths = reeds_shepp_paths(start, goal, radius)
    return paths[0] if paths else None


def reeds_shepp_length(starts, goal, radius: float):
    """Shortest Reeds-Shepp length [m] from each of ``starts`` (M, 3) or (3,) to ``goal`` (3,)."""
    arr = np.asarray(starts, dtype=float)
    single = arr.ndim == 1
    arr = np.ascontiguousarray(arr.reshape(-1, 3))
    g = np.asarray(goal, dtype=float)
    _check_inputs(arr[0] if len(arr) else g, g, radius)
    out = np.empty(arr.shape[0])
    lengths_to(arr, float(g[0]), float(g[1]), float(g[2]), float(radius), WORD_CODES, out)
    return float(out[0]) if single else out
