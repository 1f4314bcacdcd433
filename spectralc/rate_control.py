"""Rate control: the smallest file under an error bound, or the least error under a size.

Everything reuses one :class:`analysis.Analysis` (made with ``keep_bases=True``):
no eigendecomposition is repeated. The search runs on a prediction and
checks with the real metric only a few times:

* The per-vertex RMS displacement of any quantization step is known exactly
  without decoding (Parseval, :class:`ParsevalError`).
* The surface metric is roughly proportional to it; the ratio (about 0.4 for
  RMS, 2–3 for the maximum, depending on the mesh) is learnt from the
  measured points of the search itself and refined by secant steps in
  log-log space until a measured point sits just under the bound.
* Sizes are exact: encoding an analysis takes a fraction of a second.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .analysis import kept_counts, reconstruct
from .encoder import encode_analysis
from .errors import ParameterError
from .quantization import Quantizer

ERROR_KINDS = ("rms", "hausdorff")
#: The metric samples the surfaces, so a re-measurement (other face order,
#: other sample positions) can differ by about half a percent: the search
#: holds its own measurements to this fraction of the bound.
SAFETY = 0.98
#: A step is accepted once its measured error is within [ACCEPT_BELOW, SAFETY] × bound.
ACCEPT_BELOW = 0.92
MAX_MEASUREMENTS = 6
#: Kept fractions rate control tries when the caller does not fix one.
KEEP_CANDIDATES = (1.0, 0.6, 0.4)
STEP_RANGE = (1e-7, 0.5)
#: First guess of the ratio measured surface error / Parseval error, per error
#: kind, before the search has measured anything (surface RMS runs below the
#: per-vertex RMS displacement, the maximum far above it).
INITIAL_RATIO = {"rms": 0.4, "hausdorff": 2.5}
#: Keeps a ratio finite when the Parseval error of a trial is zero (lossless steps).
MIN_PROXY = 1e-300
#: The finest step searched is where quantization adds this factor to the truncation error.
FLOOR_FACTOR = 1.02
#: Bisection on the Parseval error stops after this many halvings or within this ratio of steps.
PROXY_BISECTIONS = 40
PROXY_STEP_RTOL = 1.002
#: The size search accepts a file that fills at least this fraction of the budget...
SIZE_FILL = 0.99
#: ... or stops once its step bracket is narrower than this ratio.
SIZE_STEP_RTOL = 1.01


@dataclass
class RateControlResult:
    """What a rate-control search chose and measured.

    Attributes
    ----------
    blob : bytes
        The container.
    step : float
        Quantization step chosen (relative to the diagonal).
    keep : float or int
    error : dict
        The metric of the chosen file (:func:`metrics.surface_error`).
    predicted : float
        The predicted error of the chosen step (same kind as the bound), from
        the calibrated ratio before the final measurement.
    trials : list of dict
        Every measured point: step, bytes, predicted and measured error.
    """

    blob: bytes
    step: float
    keep: object
    error: dict
    predicted: float
    trials: list = field(default_factory=list)


class ParsevalError:
    """Per-vertex RMS displacement of the decoded mesh for any step, relative to the diagonal.

    Exact for the Kirchhoff Laplacian: each patch basis is orthonormal, so a
    patch's squared position error is its coefficients' squared error, the
    dropped ones included. For the Tutte operator it is the error in the
    degree-weighted norm, a proxy. Built once per ``keep``; a call is one
    vectorised quantization of all coefficients.

    Examples
    --------
    >>> err = ParsevalError(analysis, keep=1.0)   # doctest: +SKIP
    >>> err(1e-3)                                 # doctest: +SKIP
    0.00064
    """

    def __init__(self, analysis, keep):
        counts = kept_counts(analysis, keep)
        self.kept = np.concatenate([p.coefficients[:k].ravel() for p, k in zip(analysis.patches, counts)])
        self.dropped_sq = float(sum(np.sum(p.coefficients[k:] ** 2) for p, k in zip(analysis.patches, counts)))
        self.diagonal = analysis.diagonal
        self.n = max(analysis.n_vertices, 1)
        #: The error of dropping the truncated coefficients alone (infinitely fine step).
        self.floor = float(np.sqrt(self.dropped_sq / self.n)) / self.diagonal

    def __call__(self, step):
        quantizer = Quantizer(step, self.diagonal)
        err = self.kept - quantizer.dequantize(quantizer.quantize(self.kept))
        return float(np.sqrt((err @ err + self.dropped_sq) / self.n)) / self.diagonal


def _measure(analysis, keep, step, kind):
    from .metrics import surface_error

    V = reconstruct(analysis, keep, step)
    return surface_error(analysis.vertices, analysis.faces, V, analysis.faces, with_max=(kind == "hausdorff"))


def _metric_value(err, kind):
    return err["rms"] if kind == "rms" else err["max"]


def _step_for_proxy(proxy, target_proxy, lo=STEP_RANGE[0], hi=STEP_RANGE[1]):
    """Largest step whose Parseval error is at most ``target_proxy`` (bisection in log step)."""
    if proxy(lo) > target_proxy:
        return lo
    if proxy(hi) <= target_proxy:
        return hi
    for _ in range(PROXY_BISECTIONS):
        mid = np.sqrt(lo * hi)
        if proxy(mid) <= target_proxy:
            lo = mid
        else:
            hi = mid
        if hi / lo < PROXY_STEP_RTOL:
            break
    return lo


def encode_for_error(analysis, max_error, kind="rms", keep=None, progress=None):
    """Smallest container whose measured surface error is at most ``max_error``.

    Parameters
    ----------
    analysis : analysis.Analysis
        Made with ``keep_bases=True`` (otherwise each measurement re-solves the patches).
    max_error : float
        Bound on the relative surface error (fraction of the bbox diagonal).
    kind : {"rms", "hausdorff"}
        Which figure of :func:`metrics.surface_error` is bounded: ``rms`` or ``max``.
    keep : float or int, optional
        Fix the kept coefficients; by default each of :data:`KEEP_CANDIDATES`
        is tried (truncating the spectrum beats the dead zone alone near 1e-4
        on smooth meshes) and the smallest file wins.
    progress : callable, optional
        Called with a short status string after each measurement.

    Returns
    -------
    RateControlResult

    Examples
    --------
    >>> a = analyse(V, F, keep_bases=True)                  # doctest: +SKIP
    >>> r = encode_for_error(a, 1e-3)                       # doctest: +SKIP
    >>> r.error["rms"] <= 1e-3                              # doctest: +SKIP
    True
    """
    if kind not in ERROR_KINDS:
        raise ParameterError(f"unknown error kind {kind!r} (use {', '.join(ERROR_KINDS)})")
    if not (np.isfinite(max_error) and 0 < max_error < 1):
        raise ParameterError(f"--max-error must be in (0, 1) (a fraction of the bbox diagonal), got {max_error}")
    ratio = INITIAL_RATIO[kind]
    best, trials = None, []
    for k in (KEEP_CANDIDATES if keep is None else (keep,)):
        proxy = ParsevalError(analysis, k)
        # Truncation error is more tangential than quantization noise, so its
        # metric/Parseval ratio runs lower: skip a fraction only when even half
        # the learnt ratio puts its floor over the bound.
        if keep is None and 0.5 * ratio * proxy.floor > SAFETY * max_error:
            continue
        found = _search_step(analysis, max_error, kind, k, proxy, ratio, trials, progress)
        if found is None:
            continue
        ratio = found.trials[-1]["measured"] / max(found.trials[-1]["proxy"], MIN_PROXY)
        if best is None or len(found.blob) < len(best.blob):
            best = found
    if best is None:
        measured = [t["measured"] for t in trials]
        raise ParameterError(f"could not reach a {kind} error of {max_error:g}"
                             + (f" (best measured {min(measured):.3g})" if measured else ""))
    best.trials = trials
    return best


def _search_step(analysis, max_error, kind, keep, proxy, ratio, trials, progress):
    """Coarsest step for one ``keep`` that measures under the bound, or None; appends to ``trials``."""
    best = None
    mine = []
    aim = 0.5 * (ACCEPT_BELOW + SAFETY) * max_error
    # Below the step where quantization adds 2 % to the truncation error,
    # a finer step only costs bits: no search goes there.
    finest = _step_for_proxy(proxy, FLOOR_FACTOR * proxy.floor) if proxy.floor > 0 else STEP_RANGE[0]
    for _ in range(MAX_MEASUREMENTS):
        step = _bracketed_step(mine, aim) or _step_for_proxy(proxy, SAFETY * max_error / ratio, lo=finest)
        predicted = ratio * proxy(step)
        if any(t["step"] == step for t in mine):
            break
        err = _measure(analysis, keep, step, kind)
        measured = _metric_value(err, kind)
        mine.append({"keep": keep, "step": step, "predicted": predicted, "measured": measured,
                     "proxy": proxy(step)})
        if progress:
            progress(f"keep {keep:g} step {step:.3g}: predicted {predicted:.3g}, measured {measured:.3g}")
        if measured <= SAFETY * max_error and (best is None or step > best[0]):
            best = (step, err, predicted)
        if ACCEPT_BELOW * max_error <= measured <= SAFETY * max_error:
            break
        ratio = _refit_ratio(mine, SAFETY * max_error)
    trials.extend(mine)
    if best is None:
        return None
    step, err, predicted = best
    return RateControlResult(encode_analysis(analysis, keep, step), step, keep, err, predicted, mine)


def _bracketed_step(trials, aim):
    """Log-log interpolation between the measured steps nearest ``aim`` from both sides, if any."""
    below = [t for t in trials if t["measured"] <= aim]
    above = [t for t in trials if t["measured"] > aim]
    if not below or not above:
        return None
    lo = max(below, key=lambda t: t["step"])
    hi = min(above, key=lambda t: t["step"])
    x0, x1 = np.log(lo["step"]), np.log(hi["step"])
    y0, y1 = np.log(lo["measured"]), np.log(hi["measured"])
    if not x0 < x1 or y1 <= y0:
        return None
    # Clipped regula falsi: the error curve is flat where truncation dominates
    # and steep after, so an unclipped secant can crawl along one end.
    t = np.clip((np.log(aim) - y0) / (y1 - y0), 0.25, 0.75)
    return float(np.exp(x0 + t * (x1 - x0)))


def _refit_ratio(trials, target):
    """Metric/proxy ratio to aim with next: from the measured point nearest the target in log error."""
    nearest = min(trials, key=lambda t: abs(np.log(t["measured"] / target)))
    ratio = nearest["measured"] / max(nearest["proxy"], MIN_PROXY)
    # Aim at the middle of the acceptance window.
    return ratio / (0.5 * (ACCEPT_BELOW / SAFETY + 1))


def encode_for_size(analysis, max_bytes, keep=None, progress=None, kind="rms"):
    """Least-error container of at most ``max_bytes`` bytes.

    For each kept fraction (``keep``, or each of :data:`KEEP_CANDIDATES`),
    the finest step that fits; the one with the least measured error wins.

    Parameters
    ----------
    analysis : analysis.Analysis
        Made with ``keep_bases=True``.
    max_bytes : int
    keep : float or int, optional
    progress : callable, optional
    kind : {"rms", "hausdorff"}
        Which error decides and is reported.

    Returns
    -------
    RateControlResult
    """
    results = [_fit_size(analysis, max_bytes, k, progress, kind)
               for k in (KEEP_CANDIDATES if keep is None else (keep,))]
    best = min(results, key=lambda r: _metric_value(r.error, kind))
    best.trials = [t for r in results for t in r.trials]
    return best


def _fit_size(analysis, max_bytes, keep, progress, kind):
    """The finest step for one ``keep`` whose file fits in ``max_bytes``, measured."""
    coarsest = encode_analysis(analysis, keep, STEP_RANGE[1])
    if len(coarsest) > max_bytes:
        raise ParameterError(f"no setting fits in {max_bytes} bytes (the smallest file is {len(coarsest)} bytes, "
                             "most of it connectivity)")
    # Coefficient bytes fall roughly as a power of the step: secant steps on
    # log(bytes above the coarsest file) against log(step), keeping a bracket.
    base = len(coarsest)
    fits, too_big = (STEP_RANGE[1], coarsest), None
    points = []
    step = 1e-3
    for _ in range(12):
        blob = encode_analysis(analysis, keep, step)
        if progress:
            progress(f"step {step:.3g}: {len(blob)} bytes")
        if len(blob) <= max_bytes:
            if step < fits[0]:
                fits = (step, blob)
        elif too_big is None or step > too_big:
            too_big = step
        points.append((np.log(step), np.log(max(len(blob) - base, 1))))
        if len(blob) <= max_bytes and len(blob) >= SIZE_FILL * max_bytes:
            break
        lo = too_big if too_big is not None else STEP_RANGE[0]
        if fits[0] / lo < SIZE_STEP_RTOL:
            break
        if len(points) >= 2 and points[-1][0] != points[-2][0]:
            (x0, y0), (x1, y1) = points[-2], points[-1]
            slope = (y1 - y0) / (x1 - x0) if y1 != y0 else -1.0
            guess = x1 + (np.log(max(max_bytes - base, 1)) - y1) / (slope if slope < 0 else -1.0)
        else:
            guess = np.log(step) + (np.log(2) if len(blob) > max_bytes else -np.log(2))
        # Stay strictly inside the bracket (bisect when the secant leaves it).
        lo_x, hi_x = np.log(lo), np.log(fits[0])
        if not lo_x < guess < hi_x:
            guess = 0.5 * (lo_x + hi_x)
        step = float(np.exp(guess))
    hi, blob_hi = fits
    err = _measure(analysis, keep, hi, kind)
    predicted = INITIAL_RATIO[kind] * ParsevalError(analysis, keep)(hi)
    trial = {"keep": keep, "step": hi, "bytes": len(blob_hi), "measured": _metric_value(err, kind),
             "predicted": predicted}
    return RateControlResult(blob_hi, hi, keep, err, predicted, [trial])
