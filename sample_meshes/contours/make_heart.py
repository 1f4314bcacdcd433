"""Write sample_meshes/contours/heart.obj: a closed contour of 401 points on the parametric heart curve.

    x = 16 sin³ t,  y = 13 cos t − 5 cos 2t − 2 cos 3t − cos 4t,  0 ≤ t < 2π

The points are spaced evenly by arc length, starting at 15 % of the length,, not by ``t`` (evenly in ``t``
the coordinates would be a trigonometric polynomial of degree 4, and nine
coefficients would describe them exactly). Spaced by length, the cusp at
the bottom and the dip at the top give the slowly decaying spectrum of a
shape with sharp features, like the seahorse of the chapter's Fig. 8.
Run from the repository root: ``python sample_meshes/contours/make_heart.py``.
"""

import numpy as np

from spectralc.curve_io import Curve, write_curves

N_POINTS = 401
# Dense samples of t for the arc-length parametrisation.
DENSE = 400_000
# Where the contour starts, as a fraction of its length from the top dip.
START = 0.15


def heart(n=N_POINTS):
    t = 2 * np.pi * np.arange(DENSE + 1) / DENSE
    x = 16 * np.sin(t) ** 3
    y = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    # Starting off the axis of symmetry keeps every coefficient non-zero (from the
    # bottom cusp, x would be odd and y even: only sines in x, only cosines in y).
    even = s[-1] * ((np.arange(n) / n + START) % 1.0)
    points = np.c_[np.interp(even, s, x), np.interp(even, s, y), np.zeros(n)]
    return Curve(np.round(points, 6), closed=True)


if __name__ == "__main__":
    write_curves("sample_meshes/contours/heart.obj", [heart()])
