"""The sample hand's shape (right hand, centimetres): its bones, palm and joints as one
signed distance function."""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS, chain
from usdhand.samplehand.sdf import (
    axis_frame,
    convex_polygon_sdf,
    culled,
    direction,
    dot,
    ellipsoid,
    round_cone,
    rounded_box,
    smin,
    smoothstep,
)

# finger: MP joint (x, y), spread (deg, toward +X), phalanx lengths (proximal, middle, distal
# to the tip joint), radii at MP, PIP, DIP, tip, metacarpal base (x, y)
_FINGER_TABLE = {
    "index": ((2.95, 9.25), 7.0, (4.0, 2.4, 1.45), (0.88, 0.80, 0.73, 0.67), (1.65, 2.0)),
    "middle": ((0.90, 9.55), 1.0, (4.5, 2.8, 1.60), (0.90, 0.82, 0.75, 0.69), (0.45, 2.2)),
    "ring": ((-1.10, 9.25), -5.0, (4.2, 2.65, 1.50), (0.85, 0.78, 0.71, 0.65), (-0.75, 2.0)),
    "little": ((-3.00, 8.55), -11.0, (3.5, 2.1, 1.35), (0.76, 0.68, 0.62, 0.57), (-1.85, 1.8)),
}
_FINGER_Z = -0.05               # finger centre lines at the MP joints
_FINGER_FLEX = (4.0, 5.0, 4.0)  # rest flexion at MP, PIP, DIP (degrees, toward the palm)

_THUMB_CMC = np.array([2.3, 1.4, 0.45])
_THUMB_DIRS = ((47.0, 38.0), (30.0, 12.0), (20.0, 2.0))  # metacarpal, proximal, distal
_THUMB_LENGTHS = (4.6, 3.2, 1.9)
_THUMB_RADII = (1.05, 0.98, 0.88, 0.78)

_PALM_POLY = np.array([  # inner outline (counter-clockwise); the palm is this offset by 0.9
    (-1.9, 0.6), (2.0, 0.6), (3.35, 4.0), (3.3, 8.7), (1.95, 9.85), (-0.1, 9.85),
    (-2.05, 9.3), (-3.0, 8.4), (-3.3, 4.0)])
_PALM_CORNER = 0.9   # outline corner radius
_PALM_EDGE = 0.6     # rounding of the palm's rim
_PALM_ZC = 0.15      # mid plane of the palm

_K_FINGER_SEG = 0.2      # blends between phalanges of one finger
_K_THUMB_SEG = 0.5       # and of the thumb (its MP joint is bent more)
_K_FINGER_FINGER = 0.4   # blend between adjacent fingers (small: keeps the gaps open)
_K_PALM_FINGER = 0.6
_K_THUMB = 0.9


class HandModel:
    """SDF and joints of the right sample hand."""

    def __init__(self) -> None:
        self.joints: dict[str, np.ndarray] = {"wrist": np.zeros(3)}
        self.fingers: list[list[tuple[np.ndarray, np.ndarray, float, float]]] = []
        for name in FINGERS[1:]:
            (mx, my), spread, lengths, radii, (cx, cy) = _FINGER_TABLE[name]
            mp = np.array([mx, my, _FINGER_Z])
            d0 = direction(spread, 0.0)
            pts = [mp]
            flex = 0.0
            for length, f in zip(lengths, _FINGER_FLEX):
                flex += np.radians(f)
                d = np.cos(flex) * d0 + np.sin(flex) * np.array([0.0, 0.0, 1.0])
                pts.append(pts[-1] + length * d)
            cmc = np.array([cx, cy, _FINGER_Z])
            for jn, pos in zip(chain(name), [cmc] + pts):
                self.joints[jn] = pos
            self.fingers.append([(pts[i], pts[i + 1], radii[i], radii[i + 1]) for i in range(3)])
        pts = [_THUMB_CMC]
        for (a, e), length in zip(_THUMB_DIRS, _THUMB_LENGTHS):
            pts.append(pts[-1] + length * direction(a, e))
        for jn, pos in zip(chain("thumb"), pts):
            self.joints[jn] = pos
        self.thumb = [(pts[i], pts[i + 1], _THUMB_RADII[i], _THUMB_RADII[i + 1]) for i in range(3)]
        mc = pts[1] - pts[0]
        self.thenar = (pts[0] + 0.45 * mc + np.array([-0.2, 0.3, -0.55]), axis_frame(mc),
                       np.array([2.6, 1.6, 1.05]))
        self.hypothenar = (np.array([-2.9, 4.0, 0.55]), np.eye(3), np.array([1.2, 3.0, 0.95]))
        self.wrist = (np.array([0.0, -1.2, 0.1]), np.array([2.8, 2.0, 1.75]), 1.6)

    # -- the SDF ------------------------------------------------------------------------------

    def _palm(self, p: np.ndarray):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        d2, g2x, g2y = convex_polygon_sdf(x, y, _PALM_POLY)
        d2 = d2 - _PALM_CORNER
        # half thickness: 1.35 over the palm, thinning toward the webs and toward the rim
        sy, dsy = smoothstep(5.0, 10.8, y)
        base, dbase = 1.35 - 0.55 * sy, -0.55 * dsy
        sr, dsr = smoothstep(0.0, 2.5, -d2)
        dome = 0.8 + 0.2 * sr
        half = base * dome
        dh_dy = dbase * dome
        dh_dd2 = -base * 0.2 * dsr
        re = _PALM_EDGE
        wx = d2 + re
        wy = np.abs(z - _PALM_ZC) - half + re
        gwx = np.stack([g2x, g2y, np.zeros_like(x)], axis=1)
        gwy = np.stack([-dh_dd2 * g2x, -dh_dy - dh_dd2 * g2y, np.sign(z - _PALM_ZC)], axis=1)
        mx, my = np.maximum(wx, 0.0), np.maximum(wy, 0.0)
        out = np.hypot(mx, my)
        d = np.minimum(np.maximum(wx, wy), 0.0) + out - re
        g_in = np.where((wx > wy)[:, None], gwx, gwy)
        g_out = (mx[:, None] * gwx + my[:, None] * gwy) / np.maximum(out, 1e-300)[:, None]
        return d, np.where((out > 0)[:, None], g_out, g_in)

    @staticmethod
    def _digit(p: np.ndarray, segments, k: float):
        d = None
        for a, b, r1, r2 in segments:
            s = culled(p, 0.5 * (a + b), 0.5 * np.linalg.norm(b - a) + max(r1, r2),
                        lambda q, a=a, b=b, r1=r1, r2=r2: round_cone(q, a, b, r1, r2))
            d = s if d is None else smin(d, s, k)
        return d

    def _eval(self, p: np.ndarray):
        core = smin(self._palm(p), rounded_box(p, *self.wrist), 1.5)
        for c, axes, radii in (self.hypothenar, self.thenar):
            e = culled(p, c, float(radii.max()),
                        lambda q, c=c, axes=axes, radii=radii: ellipsoid(q, c, axes, radii))
            core = smin(core, e, 1.0)
        fingers = None
        for seg in self.fingers:
            d = self._digit(p, seg, _K_FINGER_SEG)
            fingers = d if fingers is None else smin(fingers, d, _K_FINGER_FINGER)
        hand = smin(core, fingers, _K_PALM_FINGER)
        return smin(hand, self._digit(p, self.thumb, _K_THUMB_SEG), _K_THUMB)

    def sdf_grad(self, p: np.ndarray, chunk: int = 131072) -> tuple[np.ndarray, np.ndarray]:
        """SDF values (M,) and gradients (M, 3) at points (M, 3)."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        if len(p) <= chunk:
            return self._eval(p)
        parts = [self._eval(p[i:i + chunk]) for i in range(0, len(p), chunk)]
        return np.concatenate([d for d, _ in parts]), np.concatenate([g for _, g in parts])

    def sdf(self, p: np.ndarray) -> np.ndarray:
        return self.sdf_grad(p)[0]

    def project(self, p: np.ndarray, steps: int = 2) -> np.ndarray:
        """Newton steps onto the zero level set along the SDF gradient."""
        p = np.array(p, dtype=np.float64)
        for _ in range(steps):
            f, g = self.sdf_grad(p)
            g2 = np.maximum(dot(g, g), 1e-12)
            p -= (f / g2)[:, None] * g
        return p

    def bounds(self, pad: float) -> tuple[np.ndarray, np.ndarray]:
        centres, radii = [], []
        for seg in self.fingers + [self.thumb]:
            for a, b, r1, r2 in seg:
                centres += [a, b]
                radii += [r1, r2]
        for c, _, r in (self.thenar, self.hypothenar):
            centres.append(c)
            radii.append(r.max())
        c, half, _ = self.wrist
        centres += [c - half, c + half]
        radii += [0.0, 0.0]
        poly = np.concatenate([_PALM_POLY, np.full((len(_PALM_POLY), 1), _PALM_ZC)], axis=1)
        centres += list(poly)
        radii += [_PALM_CORNER + 1.35] * len(poly)
        c = np.array(centres)
        r = np.array(radii)[:, None]
        return (c - r).min(axis=0) - pad, (c + r).max(axis=0) + pad
