"""Sharp corners of a path: the turn angle between chords of a fixed length either side."""

from __future__ import annotations

from typing import List, Tuple

import numpy as np

__all__ = ["Turns", "turn_angles", "corner_indices", "corners_of_turns"]


# ---------------------------------------------------------------------- corners
# (turn angles, vertex indices, arc-length positions, loop period): see turn_angles
Turns = Tuple[np.ndarray, np.ndarray, np.ndarray, float]


def turn_angles(pts: np.ndarray, closed: bool, window: float) -> Turns:
    """Turn angle (degrees) at each vertex between the chords reaching ``window`` (arc
    length) back and ahead. Returns (turn, vertex index, arc-length position, loop period);
    closed paths (last = first) give every vertex of pts[:-1], open ones the interior ones."""
    n = len(pts)
    if closed:
        q = pts[:-1]
        m = len(q)
        ext = np.concatenate([q, q, q])  # three laps so every vertex of the middle one has a window
        idx = np.arange(m, 2 * m)
    else:
        ext = pts
        idx = np.arange(1, n - 1)
    seg = ext[1:] - ext[:-1]
    s = np.zeros(len(ext))
    np.add.accumulate(np.sqrt(np.einsum("ij,ij->i", seg, seg)), out=s[1:])  # (np.cumsum's own kernel)
    period = s[2 * m] - s[m] if closed else np.inf
    si = s[idx]
    back = np.maximum(np.searchsorted(s, si - window, side="right") - 1, 0)
    fwd = np.minimum(np.searchsorted(s, si + window, side="left"), len(ext) - 1)
    here = ext[idx]
    d1 = here - ext[back]
    d2 = ext[fwd] - here
    n12 = np.sqrt(np.einsum("ij,ij->i", d1, d1) * np.einsum("ij,ij->i", d2, d2))
    dot = np.einsum("ij,ij->i", d1, d2)
    # a zero chord (repeated vertices) turns by nothing
    cosang = np.divide(dot, n12, out=np.ones(len(idx)), where=n12 > 0)
    turn = np.degrees(np.arccos(np.minimum(np.maximum(cosang, -1.0), 1.0)))
    return turn, (idx - len(pts[:-1]) if closed else idx), si, period


def corner_indices(pts: np.ndarray, closed: bool, window: float, angle_deg: float) -> np.ndarray:
    """Vertices where the path turns by more than ``angle_deg`` between the chords reaching
    ``window`` (arc length) back and ahead; local maxima only (non-maximum suppression over
    one window). For closed paths (last = first) indices refer to pts[:-1], cyclically."""
    if len(pts) < 3 or (closed and len(pts) < 4):
        return np.zeros(0, dtype=np.int64)
    return corners_of_turns(turn_angles(pts, closed, window), closed, window, angle_deg)


def corners_of_turns(turns: Turns, closed: bool, window: float, angle_deg: float) -> np.ndarray:
    """:func:`corner_indices` from the path's :func:`turn_angles`."""
    turn, idx, pos, period = turns
    cand = np.flatnonzero(turn > angle_deg)
    if len(cand) == 0:
        return np.zeros(0, dtype=np.int64)
    taken: List[int] = []
    for c in cand[np.argsort(-turn[cand], kind="stable")].tolist():  # finite list: terminates
        ok = True
        for t in taken:
            gap = abs(pos[c] - pos[t])
            if closed:
                gap = min(gap, period - gap)
            if gap < window:
                ok = False
                break
        if ok:
            taken.append(c)
    return np.sort(idx[np.asarray(taken)]).astype(np.int64)
