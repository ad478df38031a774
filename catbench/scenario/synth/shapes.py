"""Polyline geometry of the synthetic maps (float64, local scene frame): lines, arcs, turns, offsets."""

from __future__ import annotations

import numpy as np

SPACING = 0.5
"""Metres between map points (the CAT scenes' lane centrelines are sampled every 0.5 m)."""
LATERAL_ACCEL = 2.5
"""Lateral acceleration (m/s^2) that sets the cruise speed on curved connector lanes: v = sqrt(a * radius)."""


def _resample(points: np.ndarray, spacing: float = SPACING) -> np.ndarray:
    """Evenly spaced points along a polyline, keeping both end points exactly."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    points, seg = points[keep], seg[seg > 1e-9]
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], max(1, round(s[-1] / spacing)) + 1)
    out = np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)
    out[0], out[-1] = points[0], points[-1]
    return out


def _line(p0, p1, step: float = 0.25) -> np.ndarray:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    n = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / step)))
    return p0 + np.linspace(0.0, 1.0, n + 1)[:, None] * (p1 - p0)


def _arc(center, radius: float, a0: float, a1: float, step: float = 0.1) -> np.ndarray:
    n = max(2, int(np.ceil(abs(a1 - a0) * radius / step)))
    a = np.linspace(a0, a1, n + 1)
    return np.asarray(center, float) + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def _bezier_turn(p0, h0, p3, h1, n: int = 200) -> tuple[np.ndarray, float]:
    """A cubic Bezier from pose (p0, h0) to (p3, h1) through the corner of the two tangent lines (a quarter circle
    when both legs are equal); returns the points and the mean leg length (~ the turn radius)."""
    p0, h0, p3, h1 = (np.asarray(v, float) for v in (p0, h0, p3, h1))
    a, b = np.linalg.solve(np.stack([h0, h1], axis=1), p3 - p0)
    kappa = 0.5523
    p1, p2 = p0 + kappa * a * h0, p3 - kappa * b * h1
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3
    return pts, 0.5 * (abs(a) + abs(b))


def _chain(*parts: np.ndarray) -> np.ndarray:
    out = [parts[0]]
    for part in parts[1:]:
        out.append(part[1:] if np.linalg.norm(part[0] - out[-1][-1]) < 1e-6 else part)
    return np.concatenate(out)


def _offset(points: np.ndarray, d: float) -> np.ndarray:
    """The polyline shifted by d to its left (negative d: to its right)."""
    tangent = np.gradient(points, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    return points + d * np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.asarray(points, float) @ np.array([[c, s], [-s, c]])


def _turn_speed(radius: float, limit: float) -> float:
    return float(np.clip(np.sqrt(LATERAL_ACCEL * radius), 5.0, limit))
