"""Rotation-matrix helpers (numpy, vectorised over leading axes)."""

from __future__ import annotations

import numpy as np


def angle_between(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Geodesic angle (rad) between rotations, (..., 3, 3) x (..., 3, 3) -> (...)."""
    E = np.swapaxes(Ra, -1, -2) @ Rb
    s = 0.5 * np.stack([E[..., 2, 1] - E[..., 1, 2], E[..., 0, 2] - E[..., 2, 0], E[..., 1, 0] - E[..., 0, 1]], -1)
    c = 0.5 * (np.trace(E, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(np.linalg.norm(s, axis=-1), c)  # accurate at small angles, unlike arccos


def log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (..., 3) of R (..., 3, 3); accurate away from angle pi."""
    s = 0.5 * np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    n = np.linalg.norm(s, axis=-1, keepdims=True)
    th = np.arctan2(n, c[..., None])
    return s * np.where(n > 1e-12, th / np.maximum(n, 1e-300), 1.0)


def exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of a rotation vector (..., 3) (Rodrigues)."""
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(th > 1e-12, np.sin(th) / th, 1.0)
        b = np.where(th > 1e-12, (1 - np.cos(th)) / th**2, 0.5)
    return np.eye(3) + a * K + b * (K @ K)


def axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about coordinate axis 0/1/2 by `angle` (rad)."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def from_euler(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """R = R_a(x) R_b(y) R_c(z) for `order` 'abc' (e.g. 'ZXY') and angles (..., 3) in degrees."""
    a = np.deg2rad(np.asarray(angles_deg, dtype=float))
    R = None
    for k, c in enumerate(order):
        Rk = axis_rotation("XYZ".index(c), a[..., k])
        R = Rk if R is None else R @ Rk
    return R


def euler(R: np.ndarray, order: str) -> np.ndarray:
    """Angles (..., 3) in degrees with from_euler(angles, order) == R, for Tait-Bryan orders."""
    i, j, k = ("XYZ".index(c) for c in order)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    b = np.arcsin(np.clip(sign * R[..., i, k], -1.0, 1.0))
    a = np.arctan2(-sign * R[..., j, k], R[..., k, k])
    c = np.arctan2(-sign * R[..., i, j], R[..., i, i])
    return np.degrees(np.stack([a, b, c], -1))
