"""Synthetic test meshes, as plain (V, F) arrays."""

import numpy as np
import trimesh


def sphere(subdivisions=3, radius=1.0):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices), np.asarray(s.faces)


def torus(major=40, minor=16, R=1.0, r=0.35):
    u, v = np.meshgrid(np.arange(major), np.arange(minor), indexing="ij")
    a, b = 2 * np.pi * u.ravel() / major, 2 * np.pi * v.ravel() / minor
    V = np.stack([(R + r * np.cos(b)) * np.cos(a), (R + r * np.cos(b)) * np.sin(a), r * np.sin(b)], axis=1)
    idx = lambda i, j: (i % major) * minor + (j % minor)
    i, j = u.ravel(), v.ravel()
    F = np.concatenate([np.stack([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], 1),
                        np.stack([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)], 1)])
    return V, F


def grid(nx=20, ny=20, noise=0.0, seed=0):
    """An open, regular, planar triangulated grid (many repeated Laplacian eigenvalues)."""
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float), indexing="ij")
    rng = np.random.default_rng(seed)
    z = noise * rng.standard_normal(x.size)
    V = np.stack([x.ravel(), y.ravel(), z], axis=1)
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + j).ravel()
    F = np.concatenate([np.stack([a, a + ny, a + ny + 1], 1), np.stack([a, a + ny + 1, a + 1], 1)])
    return V, F


def components():
    """A sphere, a torus and a grid side by side: several connected components."""
    parts = [sphere(2), torus(20, 8), grid(8, 8)]
    Vs, Fs, offset = [], [], 0
    for k, (V, F) in enumerate(parts):
        Vs.append(V / np.ptp(V, axis=0).max() + [2.0 * k, 0, 0])
        Fs.append(F + offset)
        offset += len(V)
    return np.concatenate(Vs), np.concatenate(Fs)


def with_isolated_vertices(V, F, count=5, seed=1):
    rng = np.random.default_rng(seed)
    return np.concatenate([V, rng.uniform(-1, 1, (count, 3))]), F


def noisy(V, F, sigma=0.01, seed=2):
    rng = np.random.default_rng(seed)
    return V + sigma * rng.standard_normal(V.shape), F


def wavy_sheet(n=80, amplitude=0.02):
    """A flat open sheet of ``n × n`` vertices (``grid``'s unit spacing) whose heights wander by ``amplitude`` edges.

    The heights follow ``sin(6x) cos(5y)`` at integer ``x, y``: a deterministic roughness, as of a
    scanned flat part, not a smooth wave.
    """
    V, F = grid(n, n, noise=0.0, seed=3)
    V = V.copy()
    V[:, 2] += amplitude * np.sin(6 * V[:, 0]) * np.cos(5 * V[:, 1])
    return V, F
