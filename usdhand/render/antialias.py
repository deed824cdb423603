"""FXAA: anti-aliasing as an image post-process, for renders drawn without multisampling.

Timothy Lottes' FXAA 3.11 ("quality" variant) in numpy: a pixel whose 4-neighbourhood luma
range is large is an edge pixel; the edge runs horizontally or vertically (whichever the 3x3
second differences say); the search walks along the edge, between the pixel's row and the
neighbour row across it, until the luma leaves the edge's average, and the pixel is blended
towards the neighbour across by how close it is to the nearer end of the edge (0..0.5), or by
the sub-pixel term for isolated pixels. Only the edge pixels (a few percent of a hand render)
go through the search, so a 512x512 image takes a few milliseconds. On llvmpipe this costs a
fraction of what 4x multisampling does (see ``usdhand.render.offscreen``).
"""
from __future__ import annotations

import numpy as np

LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32) / 255.0
EDGE_THRESHOLD = 0.125
"""Edge when the local luma range exceeds this fraction of the local maximum (FXAA 'high')."""
EDGE_THRESHOLD_MIN = 0.0625
"""... and this absolute luma range (skips smoothly shaded skin; FXAA 'high')."""
SUBPIX = 0.75
"""Strength of the sub-pixel (isolated pixel) blend: FXAA's default."""
SEARCH_STEPS = 12
"""Pixels searched along an edge in each direction."""


def fxaa(rgb: np.ndarray) -> np.ndarray:
    """An (H, W, 3) uint8 image with its aliased edges smoothed (a new array)."""
    img = np.asarray(rgb)
    h, w = img.shape[:2]
    luma = img[..., :3] @ LUMA
    p = np.pad(luma, 1, mode="edge")
    m, n, s, west, e = p[1:-1, 1:-1], p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:]
    hi = np.maximum(np.maximum(np.maximum(n, s), np.maximum(west, e)), m)
    lo = np.minimum(np.minimum(np.minimum(n, s), np.minimum(west, e)), m)
    rng = hi - lo
    ys, xs = np.nonzero(rng >= np.maximum(EDGE_THRESHOLD_MIN, EDGE_THRESHOLD * hi))
    out = img.copy()
    if not len(ys):
        return out
    pf, row = p.ravel(), w + 2
    i = (ys + 1) * row + xs + 1  # in the padded image
    M, N, S, W, E = pf[i], pf[i - row], pf[i + row], pf[i - 1], pf[i + 1]
    NW, NE, SW, SE = pf[i - row - 1], pf[i - row + 1], pf[i + row - 1], pf[i + row + 1]
    edge_horz = (np.abs(NW + SW - 2 * W) + 2 * np.abs(N + S - 2 * M) + np.abs(NE + SE - 2 * E))
    edge_vert = (np.abs(NW + NE - 2 * N) + 2 * np.abs(W + E - 2 * M) + np.abs(SW + SE - 2 * S))
    horz = edge_horz >= edge_vert  # the edge runs along x: blend across it in y
    before, after = np.where(horz, N, W), np.where(horz, S, E)
    toward_before = np.abs(before - M) >= np.abs(after - M)
    gradient = np.maximum(np.abs(before - M), np.abs(after - M))
    across = np.where(toward_before, -1, 1)
    mid = 0.5 * (M + np.where(toward_before, before, after))  # luma half-way across the edge
    # the pixel across the edge, and the step along it
    cy = np.clip(ys + np.where(horz, across, 0), 0, h - 1)
    cx = np.clip(xs + np.where(horz, 0, across), 0, w - 1)
    dy, dx = np.where(horz, 0, 1), np.where(horz, 1, 0)

    flat = luma.ravel()
    steps = np.arange(1, SEARCH_STEPS + 1)[:, None]
    cols = np.arange(len(ys))

    def walk(sign: int) -> tuple[np.ndarray, np.ndarray]:
        """Distance to where the edge ends in direction ``sign`` (SEARCH_STEPS if it does
        not), and the luma there relative to ``mid``: all steps at once, (steps, pixels)."""
        oy, ox = sign * steps * dy, sign * steps * dx
        val = 0.5 * (flat[np.clip(ys + oy, 0, h - 1) * w + np.clip(xs + ox, 0, w - 1)]
                     + flat[np.clip(cy + oy, 0, h - 1) * w + np.clip(cx + ox, 0, w - 1)]) - mid
        done = np.abs(val) >= 0.25 * gradient
        found = done.any(axis=0)
        first = np.where(found, done.argmax(axis=0), SEARCH_STEPS - 1)
        return (first + 1).astype(np.float32), val[first, cols]

    dist_n, end_n = walk(-1)
    dist_p, end_p = walk(+1)
    nearer_n = dist_n < dist_p
    below = (M - mid) < 0
    good = np.where(nearer_n, (end_n < 0) != below, (end_p < 0) != below)
    edge_offset = np.where(good, 0.5 - np.minimum(dist_n, dist_p) / (dist_n + dist_p), 0.0)
    average = (2 * (N + S + W + E) + NW + NE + SW + SE) / 12.0
    c = np.clip(np.abs(average - M) / rng.ravel()[ys * w + xs], 0.0, 1.0)
    subpix = ((-2 * c + 3) * c * c) ** 2 * SUBPIX
    t = np.maximum(edge_offset, subpix)[:, None]
    blended = (1 - t) * img[ys, xs].astype(np.float32) + t * img[cy, cx].astype(np.float32)
    out[ys, xs] = np.round(blended).astype(np.uint8)
    return out
