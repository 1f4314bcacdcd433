"""Encoding contours at a step or under an error bound (rate control).

A contour's synthesis is one inverse FFT, so unlike the mesh codec's search
(:mod:`spectralc.rate_control`) nothing here needs predicting: the search
bounds the exact per-point displacement of the decoded points,

* ``rms``: its RMS, computed in coefficient space (Parseval,
  :func:`curve_codec.point_rms_error`);
* ``hausdorff``: its maximum, from a reconstruction,

and then measures the polyline distance of :func:`curve_metrics.polyline_error`
on the chosen file. The displacement bounds that distance: a decoded point is
at most its displacement away from the original polyline, and a point between
two decoded points at most the interpolated displacement. So the measured
distance lands under the bound too; if it did not, the step is refined.
"""

from __future__ import annotations

import numpy as np

from . import curve_codec
from .codec import DEFAULT_MAX_ERROR
from .errors import ParameterError
from .rate_control import ERROR_KINDS, KEEP_CANDIDATES, SAFETY, STEP_RANGE, RateControlResult

#: Bisection stops when the bracket's steps are within this ratio.
STEP_TOLERANCE = 1.01
#: Factor by which the first guess is widened into a bracket.
BRACKET = 4.0
#: Refinements of the step when the measured distance is over the bound.
MAX_REFINEMENTS = 4
#: Arc-length samples per direction of the final check (stratified, so the
#: RMS of a long contour is already steady; it keeps a 1M-point check cheap).
CHECK_SAMPLES = 100_000


def point_error(analysis, keep, step, kind):
    """Relative per-point displacement (RMS or max) of the decoded polylines for these settings."""
    if kind == "rms":
        return curve_codec.point_rms_error(analysis, keep, step)
    decoded = curve_codec.reconstruct(analysis, keep, step)
    worst = max(float(np.sqrt(np.max(np.sum((d.points - c.points) ** 2, axis=1))))
                for c, d in zip(analysis.curves, decoded))
    return worst / analysis.diagonal


def largest_step(analysis, keep, bound, kind):
    """Largest step whose per-point error is at most ``bound``, or None (bisection in log step)."""
    lo, hi = STEP_RANGE
    if point_error(analysis, keep, lo, kind) > bound:
        return None
    # Quantization noise of step s is about s/√12 per coordinate: start near
    # it and bracket by factors of BRACKET before bisecting.
    step = float(np.clip(bound * 2.0, lo, hi))
    if point_error(analysis, keep, step, kind) <= bound:
        lo = step
        while lo < hi and point_error(analysis, keep, min(lo * BRACKET, hi), kind) <= bound:
            lo = min(lo * BRACKET, hi)
        hi = min(lo * BRACKET, hi)
    else:
        hi = step
        while hi / BRACKET > lo and point_error(analysis, keep, hi / BRACKET, kind) > bound:
            hi /= BRACKET
        lo = max(hi / BRACKET, lo)
    while hi / lo > STEP_TOLERANCE:
        mid = float(np.sqrt(lo * hi))
        if point_error(analysis, keep, mid, kind) <= bound:
            lo = mid
        else:
            hi = mid
    return lo


def encode_for_error(analysis, max_error, kind="rms", keep=None):
    """Smallest container whose decoded polylines stay within ``max_error`` of the input.

    Parameters
    ----------
    analysis : curve_codec.CurveAnalysis
    max_error : float
        Bound, relative to the bounding-box diagonal, on both the per-point
        displacement and the measured polyline distance.
    kind : {"rms", "hausdorff"}
        Bound the RMS or the maximum.
    keep : float or int, optional
        Fix the kept coefficients; by default each of the mesh codec's
        :data:`~spectralc.rate_control.KEEP_CANDIDATES` is tried, cut at whole
        cosine/sine pairs, and the smallest file wins.

    Returns
    -------
    spectralc.rate_control.RateControlResult
        ``error`` is :func:`curve_metrics.polyline_error` of the chosen file;
        ``predicted`` the per-point displacement; ``trials`` one entry per
        kept fraction tried.
    """
    from .curve_metrics import MIN_SAMPLES, polyline_error

    if kind not in ERROR_KINDS:
        raise ParameterError(f"unknown error kind {kind!r} (use {', '.join(ERROR_KINDS)})")
    if not (np.isfinite(max_error) and 0 < max_error < 1):
        raise ParameterError(f"--max-error must be in (0, 1) (a fraction of the bbox diagonal), got {max_error}")
    bound = SAFETY * max_error
    best, trials = None, []
    stored = None
    for k in (KEEP_CANDIDATES if keep is None else (keep,)):
        # A fraction that keeps at least what the dead zone left of a finer
        # candidate cuts nothing: same file.
        if stored is not None and np.all(curve_codec.kept_counts(analysis, k) >= stored):
            continue
        step = largest_step(analysis, k, bound, kind)
        if step is None:
            continue
        stored = curve_codec.quantize(analysis, k, step)[0]
        blob = curve_codec.encode_analysis(analysis, k, step)
        trials.append({"keep": k, "step": step, "bytes": len(blob)})
        if best is None or len(blob) < len(best[2]):
            best = (k, step, blob)
    if best is None:
        raise ParameterError(f"could not reach a {kind} error of {max_error:g}")
    k, step, blob = best
    for _ in range(MAX_REFINEMENTS):
        decoded = curve_codec.reconstruct(analysis, k, step)
        samples = min(CHECK_SAMPLES, max(MIN_SAMPLES, analysis.n_points))
        err = polyline_error(analysis.curves, decoded, samples=samples, with_max=(kind != "rms"))
        measured = err["rms"] if kind == "rms" else err["max"]
        trials.append({"keep": k, "step": step, "bytes": len(blob), "measured": measured})
        if measured <= max_error:
            break
        step /= 2
        blob = curve_codec.encode_analysis(analysis, k, step)
    else:
        raise ParameterError(f"could not reach a {kind} error of {max_error:g} (measured {measured:.3g})")
    return RateControlResult(blob, step, k, err, point_error(analysis, k, step, kind), trials)


def encode(curves, keep=None, step=None, max_error=None, kind="rms"):
    """Compress polylines into ``.spc`` container bytes.

    Parameters
    ----------
    curves : list of spectralc.curve_io.Curve
    keep : float or int, optional
        Fraction of each polyline's coefficients kept, or a count; unset:
        searched with ``max_error``, else all.
    step : float, optional
        Quantization step relative to the bounding-box diagonal.
    max_error : float, optional
        Instead of a step: the relative error to stay under
        (:func:`encode_for_error`); with neither, the mesh codec's default
        bound :data:`spectralc.codec.DEFAULT_MAX_ERROR`.
    kind : {"rms", "hausdorff"}

    Returns
    -------
    bytes

    Examples
    --------
    >>> from spectralc.curve_io import Curve
    >>> t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    >>> ring = Curve(np.c_[np.cos(t), np.sin(3 * t), 0 * t], closed=True)
    >>> [c.points.shape for c in curve_codec.decode(encode([ring], step=1e-4))]
    [(100, 3)]
    """
    if step is not None and max_error is not None:
        raise ParameterError("give a quantization step or a maximum error, not both")
    analysis = curve_codec.analyse(curves)
    if step is not None:
        return curve_codec.encode_analysis(analysis, 1.0 if keep is None else keep, step)
    return encode_for_error(analysis, DEFAULT_MAX_ERROR if max_error is None else max_error, kind, keep).blob
