"""Rate control: the smallest file under an error bound, or the least error under a size.

Everything reuses one :class:`analysis.Analysis` (made with ``keep_bases=True``):
no eigendecomposition is repeated. The search runs on estimates and
measures the real metric once, to verify:

* The per-vertex RMS displacement of any quantization step is known exactly
  without decoding (Parseval, :class:`ParsevalError`); it places the first
  step.
* The reconstruction shares the original's faces, so the surface error has a
  closed-form first-order estimate (:func:`metrics.displacement_error`,
  O(n)): within about 1 % of the metric's RMS. Secant steps on it find the
  coarsest step under the bound.
* One measurement with :func:`metrics.surface_error` (vertex, edge and face
  samples, so its ``max`` is ``compare``'s; with its exact engine, which
  measures the same samples without pymeshlab, :data:`EXACT_REACH_EDGES`)
  verifies the chosen step. A candidate whose vertices alone already break
  the max/RMS rule (:func:`metrics.vertex_max`, exact and a few hundred
  queries) is set aside without one (:data:`PRUNE_SLACK`).
  The estimate's own moments give the relative standard error
  of the measured RMS for any sample count: it draws the fewest samples whose
  error is :data:`TARGET_RELATIVE_SE` (``compare`` draws 60,000, or one per
  vertex on bigger meshes), and the bound is kept with :data:`CONFIDENCE_Z`
  of them to spare for ``compare``'s independent draw. The max is measured on
  ``compare``'s own samples, searched farthest-displaced first (:func:`_verify`).
  If the measurement disagrees with the estimate, the ratio between them
  recalibrates the estimate and the search runs again.
* Sizes are exact: encoding an analysis takes a fraction of a second.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import detail, predictive, transform
from .analysis import basis_sample, kept_counts, reconstruct
from .encoder import encode_analysis
from .errors import ParameterError
from .quantization import Quantizer

#: "vertex" bounds the RMS per-vertex displacement (:func:`metrics.vertex_rms`):
#: vertices stay put, so no detail layer trades tangential accuracy.
ERROR_KINDS = ("rms", "hausdorff", "vertex")
#: Candidates whose estimated reconstruction flips more than this fraction of
#: the faces (normal turned by more than 90°) are not chosen.
MAX_FLIPPED = 1e-3
#: Under an RMS bound, a candidate whose measured maximum surface error exceeds
#: this many times its RMS is set aside (a plain file's is usually 4-8 times,
#: Draco's about 4; truncated spectra and coarse layers reach 14); it is
#: chosen only when no candidate keeps within it.
MAX_TO_RMS = 10.0
#: Up to this many vertices rate control searches every candidate side by
#: side; above, plain x/y/z files are searched only when no layer qualifies.
ALL_CANDIDATES_VERTICES = 20000
#: The metric samples the surfaces, so a re-measurement (other face order,
#: other sample positions) can differ by about half a percent: the search
#: holds its own measurements to this fraction of the bound at least.
SAFETY = 0.98
#: A verified step is accepted once its measured error is within
#: [ACCEPT_BELOW, margin] × bound; below it, the step was needlessly fine.
ACCEPT_BELOW = 0.93
#: Standard errors of the measured RMS kept between it and the bound: two
#: independent draws (ours and ``compare``'s) differ by sqrt(2) of them, so
#: 3 leaves a one-sided chance below 2e-3 that ``compare`` reads over it.
CONFIDENCE_Z = 3.0
#: Measurements of the real metric: one verifies; more only when it
#: disagrees with the estimate.
MAX_MEASUREMENTS = 3
#: Estimator evaluations per step search (each is one reconstruction).
MAX_ESTIMATES = 10
#: The search on the estimate stops within this relative distance of its aim.
ESTIMATE_TOLERANCE = 0.004
#: The estimate aims this fraction of the bound under the accepted margin:
#: the calibrated estimate's error (about 0.5 %) plus sampling noise.
ESTIMATE_SLACK = 0.01
#: A step whose estimate is set aside (a layer flipping faces) is followed by
#: this fraction of it, while no finer step is known (the calibrated proxy had
#: no error to go on and sent the search to the finest step: horse at 1e-3,
#: 0.0143 -> 1e-7, then ten estimates climbing back).
FLIP_BACKOFF = 0.75
#: ... at most this many times in a row (a candidate that flips at 0.56 of
#: its first step is set aside: horse at 1e-3, alpha 8 with a base at 4 steps);
MAX_FLIP_BACKOFFS = 2
#: ... and the search stops within this ratio under a step that flips (the
#: bracket is bisected; finer than this the flip limit is not worth estimates).
FLIP_STEP_RTOL = 1.02
#: A layer's search that ended there with its estimate under this fraction
#: of its aim is flip-limited: the next layer (a finer base) is searched beside it.
FLIP_LIMITED = 0.95
#: Inside a bracket, the interpolated step stays within this part of it.
REGULA_FALSI_CLIP = (0.1, 0.9)
#: Slopes of log error against log step a secant step may assume.
SECANT_SLOPES = (0.2, 2.0)
#: The verifying measurement draws the fewest face (and edge) samples per
#: direction whose RMS has this relative standard error, from the estimate's
#: moments (:func:`verification_samples`). With :data:`CONFIDENCE_Z` of them
#: for two draws (3 * sqrt(2) * 0.004 = 0.017) the confidence margin stays
#: inside the fixed one (1 - :data:`SAFETY`), so the search aims where
#: 60,000 samples had it aim: a one-sided chance below 2e-3 that
#: ``compare``'s own draw reads the file over the bound it was verified under.
TARGET_RELATIVE_SE = 0.004
#: ... but never fewer than this many (the estimate's moments are first order).
MIN_VERIFY_SAMPLES = 4000
#: The sample count the verifying measurement used before it followed the
#: statistics (the project's standard, ``compare``'s); a reference for tests.
VERIFY_SAMPLES = 60000
#: The measurements use the metric's exact engine (the same samples and
#: closest-point distances as pymeshlab, to its float32 rounding, without its
#: import and round trip: on horse 0.9 s of CPU against 1.6 s at 60,000
#: samples, bench/RESULTS.md) while no vertex moved by more than this many
#: median edge lengths: the exact search runs every query to its end, which
#: crawls on a reconstruction far from its original, where pymeshlab's
#: engine bounds its search (:data:`metrics.SEARCH_EDGES`).
EXACT_REACH_EDGES = 4.0
#: Under an RMS bound, a candidate whose vertices alone (:func:`metrics.vertex_max`,
#: exact and a lower bound of the measured max) are farther than
#: :data:`MAX_TO_RMS` times its calibrated RMS estimate, with this fraction to
#: spare for the estimate's error (about 1 %) and sampling noise, is set aside
#: without a measurement (horse at 7e-5: alpha 4's layer, 14 times).
PRUNE_SLACK = 0.05
#: A candidate is set aside during its search already when an estimate within
#: :data:`EARLY_PRUNE_BAND` of the aim has a closed-form max above
#: :data:`MAX_TO_RMS` times its RMS and a vertex maximum above it with
#: :data:`EARLY_PRUNE_SLACK` to spare (the ratio moves little over a few
#: percent of step: horse's alpha-4 layer at 7e-5 was 14.3 times its RMS at
#: the step found, 15.1 by the estimate, three evaluations earlier).
EARLY_PRUNE_BAND = 0.05
EARLY_PRUNE_SLACK = 0.15
#: The vertex maximum is computed only for candidates whose closed-form
#: max/RMS ratio (the largest normal displacement at a corner, within 6 % of
#: the measured ratio near the default and up to 45 % above it at 1e-3) is above
#: this fraction of :data:`MAX_TO_RMS`: below, the 10x rule cannot apply.
VERTEX_MAX_FROM = 0.55
#: Two modes' first files (found on the estimate, before any measurement)
#: "separate clearly" when one is more than this fraction larger: only the
#: smaller is measured, saving the other's measurement. A measurement that
#: lands in [ACCEPT_BELOW, SAFETY] of the bound keeps the file; on 35 small
#: and sample meshes the measured search moved a first file down by at most
#: 0.6 % (up by as much as 9.5 %, which only widens the gap; bench/RESULTS.md, issue 13).
SEPARATION = 0.02
#: Kept fractions rate control tries when the caller does not fix one.
KEEP_CANDIDATES = (1.0, 0.6, 0.4)
STEP_RANGE = (1e-7, 0.5)
#: First guess of the ratio measured surface error / Parseval error, per error
#: kind, which places the first estimate (surface RMS runs below the
#: per-vertex RMS displacement, the maximum far above it).
INITIAL_RATIO = {"rms": 0.4, "hausdorff": 2.5, "vertex": 1.0}
#: The measured / estimated RMS a layer's search starts from (plain files
#: start from 1): the first-order estimate reads a layer's surface error a
#: few percent high (measured/estimated at 5e-5..1e-3 on the six shared
#: meshes and spot, 20 layered trials: 0.955-0.997, median 0.975; plain and
#: predictive files 0.98-1.01), so starting from 1 lands the first file low,
#: often under ACCEPT_BELOW, and costs a second search and measurement.
LAYER_INITIAL_RATIO = 0.97
#: Keeps a ratio finite when an error is zero (lossless steps).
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
    error : dict or None
        The metric of the chosen file (:func:`metrics.surface_error`); None
        for a file found on the estimate alone and not measured (``rival``,
        ``measure=False``).
    predicted : float
        The predicted error of the chosen step (same kind as the bound), from
        the calibrated ratio before the final measurement.
    trials : list of dict
        Every real measurement: keep, step, bytes, estimated, predicted
        (estimate × the calibration learnt so far) and measured error, face
        samples per direction and the measured RMS's relative standard error.
    estimates : int
        Closed-form estimates evaluated (one reconstruction each).
    layer : detail.Layer or None
        The detail layer of the chosen file (None: plain x/y/z coefficients).
    """

    blob: bytes
    step: float
    keep: object
    error: dict
    predicted: float
    trials: list = field(default_factory=list)
    estimates: int = 0
    layer: object = None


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


#: A layer's estimates reuse the outlier vertices chosen at the nearest step
#: where they were chosen exactly while the steps are within this ratio:
#: choosing them is six exact distance searches (0.5 s on horse), and the
#: search's steps near the aim are within a few percent of each other. The
#: files (:meth:`_Estimate.blob`) and what is measured always choose exactly.
RESELECT_RATIO = 1.1
#: Exact layer codings an estimate keeps (the search's best step so far and the last).
KEPT_CODINGS = 2


class _Estimate:
    """Closed-form surface error (:func:`metrics.displacement_error`) of one candidate's steps, memoised.

    A candidate is ``(keep, layer)``: a kept fraction of plain x/y/z
    coefficients (``layer`` None) or a :class:`detail.Layer`. A layer whose
    reconstruction flips more than :data:`MAX_FLIPPED` of the faces counts as
    infinitely wrong, so the search moves to finer steps. ``reference`` and
    ``proxy`` (:class:`metrics.FaceGeometry` of the original, and the
    candidate's :class:`ParsevalError`) are shared when the caller has them.
    """

    def __init__(self, analysis, candidate, kind, reference=None, proxy=None):
        from .metrics import FaceGeometry

        self.analysis, self.candidate, self.kind = analysis, candidate, kind
        #: :class:`metrics.FaceGeometry` of the original, shared by the candidates.
        self.reference = FaceGeometry(analysis.vertices, analysis.faces) if reference is None else reference
        #: Where a plain file is estimated: the patches whose bases were kept
        #: (:func:`analysis.basis_sample`), or None for the whole mesh. A layer
        #: has every basis (:func:`detail.available`).
        self.sample = basis_sample(analysis) if candidate[1] is None else None
        #: On a sample, the vertex RMS of the whole mesh and of the sample (:class:`ParsevalError`, exact):
        #: their ratio carries the sample's estimate to the whole mesh.
        self.scale = None if self.sample is None else (proxy or ParsevalError(analysis, candidate[0]),
                                                       ParsevalError(self.sample, candidate[0]))
        self.evaluations = {}
        self.last = None  # (step, positions estimated on): the verification usually measures the last one
        self.codings = {}  # step -> detail.LayerFile, exact (at most KEPT_CODINGS)
        #: Whether the last search stopped under steps that flip faces, short of its aim (:data:`FLIP_LIMITED`).
        self.flip_limited = False

    def _estimated_on(self):
        """``(mesh, its FaceGeometry)`` the estimates are made on: the analysis, or its sample."""
        if self.sample is None:
            return self.analysis, self.reference
        return self.sample, _sample_reference(self.sample, self.reference)

    def __call__(self, step):
        if step not in self.evaluations:
            from .metrics import FaceGeometry, displacement_error, flipped_fraction, vertex_rms

            a, ref = self._estimated_on()
            X = self._estimated_positions(step)
            test = FaceGeometry(X, a.faces)
            estimate = {**displacement_error(a.vertices, X, a.faces, reference=ref, test=test),
                        "vertex_rms": vertex_rms(a.vertices, X, diag=ref.diag),
                        "flipped": flipped_fraction(a.vertices, X, a.faces, reference=ref, test=test)}
            if self.scale is not None:
                # A ratio estimator: the whole mesh's vertex error is known exactly, and the sample gives
                # the surface error per unit of it. On the 1M-vertex mesh (343 of 1,712 patches) it read
                # the whole mesh's estimate 0.984-0.995 times, the sample's own figure 0.981-0.992.
                whole, part = (err(step) for err in self.scale)
                ratio = whole / part if part > 0 else 1.0
                estimate.update(rms=estimate["rms"] * ratio, vertex_rms=estimate["vertex_rms"] * ratio,
                                mean_sq=[m * ratio * ratio for m in estimate["mean_sq"]])
            self.evaluations[step] = estimate
            self.last = (step, X)
        return self.evaluations[step]

    def _estimated_positions(self, step):
        keep, layer = self.candidate
        if layer is None:
            return reconstruct(self.analysis if self.sample is None else self.sample, keep, step)
        near = [s for s in self.codings if max(s / step, step / s) <= RESELECT_RATIO]
        if not near:
            return self.coding(step).positions
        nearest = self.codings[min(near, key=lambda s: abs(np.log(s / step)))]
        return detail.code(self.analysis, layer, step, chosen=nearest.selected).positions

    def coding(self, step):
        """The layer's exact :class:`detail.LayerFile` at ``step`` (memoised, the latest :data:`KEPT_CODINGS`)."""
        if step not in self.codings:
            self.codings[step] = detail.code(self.analysis, self.candidate[1], step)
            while len(self.codings) > KEPT_CODINGS:
                self.codings.pop(next(iter(self.codings)))
        return self.codings[step]

    def is_coded(self, step):
        """Whether ``step``'s file is known without coding it again (plain files: always cheap)."""
        return self.candidate[1] is None or step in self.codings

    def blob(self, step):
        """The container of ``step``."""
        keep, layer = self.candidate
        return encode_analysis(self.analysis, keep, step) if layer is None else detail.container(
            self.analysis, self.coding(step))

    def vertex_max(self, step):
        """:func:`metrics.vertex_max` of ``step``'s reconstruction (memoised); None where it is not worth it.

        Not computed (None) when the closed-form max/RMS ratio is under
        :data:`VERTEX_MAX_FROM` of :data:`MAX_TO_RMS`, or a vertex moved too
        far for the exact search (:func:`_engine`). On a sample
        (:attr:`sample`), the largest of its vertices.
        """
        from .metrics import vertex_max

        estimate = self(step)
        if "vertex_max" not in estimate:
            a, ref = self._estimated_on()
            X = self.positions(step) if self.sample is None else self._estimated_positions(step)
            plausible = estimate["max"] > VERTEX_MAX_FROM * MAX_TO_RMS * estimate["rms"]
            estimate["vertex_max"] = (vertex_max(a.vertices, X, a.faces, ref)
                                      if plausible and _engine(a, X, ref) == "exact" else None)
        return estimate["vertex_max"]

    def positions(self, step):
        """The decoded positions of ``step``'s file."""
        keep, layer = self.candidate
        if layer is not None:
            return self.coding(step).positions
        if self.sample is None and self.last is not None and self.last[0] == step:
            return self.last[1]
        return reconstruct(self.analysis, keep, step)

    def value(self, step):
        estimate = self(step)
        if self.candidate[1] is not None and estimate["flipped"] > MAX_FLIPPED:
            return np.inf
        return _metric_value(estimate, self.kind)


def verification_samples(analysis, estimate, at_least=0):
    """Face samples per direction for the verifying measurement, and the RMS's relative standard error there.

    The fewest whose relative standard error (:func:`metrics.rms_relative_se`
    of the estimated distribution of squared distances) is at most
    :data:`TARGET_RELATIVE_SE`, at least :data:`MIN_VERIFY_SAMPLES`; never
    more than ``compare`` draws (nor fewer than ``at_least``). On the
    1,002-vertex spot at the default bound that is about 12,000 instead of
    60,000 (bench/RESULTS.md, issue 13).
    """
    from .metrics import rms_relative_se

    ceiling = _compare_samples(analysis)
    wanted = VERIFY_SAMPLES * (rms_relative_se(estimate, VERIFY_SAMPLES) / TARGET_RELATIVE_SE) ** 2
    samples = int(min(ceiling, max(MIN_VERIFY_SAMPLES, at_least, np.ceil(wanted))))
    return samples, rms_relative_se(estimate, samples)


def _compare_samples(analysis):
    """The face samples per direction ``compare`` draws on this mesh."""
    from .metrics import MIN_SAMPLES

    return max(MIN_SAMPLES, analysis.n_vertices)


def _sample_reference(sample, reference):
    """:class:`metrics.FaceGeometry` of a :func:`analysis.basis_sample`, relative to the whole mesh's diagonal."""
    from .metrics import FaceGeometry

    if "reference" not in sample.cache:
        geometry = FaceGeometry(sample.vertices, sample.faces)
        geometry.diag = reference.diag  # its errors are fractions of the mesh's diagonal, as the bound is
        sample.cache["reference"] = geometry
    return sample.cache["reference"]


def _engine(mesh, X, reference):
    """The metric engine that measures ``X`` against ``mesh``: "exact", unless a vertex moved too far.

    Too far: more than :data:`EXACT_REACH_EDGES` median edge lengths of
    ``mesh``'s, those of ``reference`` (its :class:`metrics.FaceGeometry`,
    which the verification then reuses).
    """
    reach = EXACT_REACH_EDGES * reference.median_edge
    moved = np.einsum("ij,ij->i", X - mesh.vertices, X - mesh.vertices).max(initial=0.0)
    return "exact" if moved <= reach * reach else "pymeshlab"


def _verify(mesh, X, samplenum, reference=None):
    """The metric of decoded positions ``X`` of ``mesh``: the RMS on ``samplenum`` samples, the max on ``compare``'s.

    A sampled maximum keeps growing with the sample count, so the max/RMS
    rule (:data:`MAX_TO_RMS`) and the reported max are judged on
    ``compare``'s count (cheburashka at 3e-4: 9.98 times its RMS on 32,827
    samples, 10.4 on 60,000), which the exact engine searches
    farthest-displaced first (:func:`metrics.surface_error`'s
    ``max_samplenum``): on cheburashka at the default, 256 exact queries per
    direction instead of 126,669. Where a vertex moved too far for it, pymeshlab measures
    ``compare``'s count in full. With the vertex RMS. ``reference``:
    :class:`metrics.FaceGeometry` of ``mesh``, made here when the caller has none.
    """
    from .metrics import FaceGeometry, surface_error, vertex_rms

    reference = FaceGeometry(mesh.vertices, mesh.faces) if reference is None else reference
    engine, everything = _engine(mesh, X, reference), _compare_samples(mesh)
    samples = samplenum if engine == "exact" else everything
    err = surface_error(mesh.vertices, mesh.faces, X, mesh.faces, samplenum=samples, with_max=True,
                        engine=engine, max_samplenum=everything, reference=reference)
    return {**err, "vertex_rms": vertex_rms(mesh.vertices, X)}


def _measure(analysis, V, samplenum, reference=None):
    """:func:`_verify` of an analysis's decoded positions ``V``, with the flipped fraction.

    ``reference``: :class:`metrics.FaceGeometry` of the analysis, when the caller has it.
    """
    from .metrics import flipped_fraction

    return {**_verify(analysis, V, samplenum, reference),
            "flipped": flipped_fraction(analysis.vertices, V, analysis.faces, reference=reference)}


def _metric_value(err, kind):
    return {"rms": err["rms"], "hausdorff": err["max"], "vertex": err["vertex_rms"]}[kind]


def candidates(analysis, kind, keep=None, layers=True):
    """What :func:`encode_for_error` tries: ``(keep, layer)`` pairs.

    Plain x/y/z coefficients for each kept fraction (``keep``, or each of
    :data:`KEEP_CANDIDATES`), and each of :data:`detail.CANDIDATES` as a
    layer (whose detail keeps every coefficient), unless ``layers`` is False,
    ``keep`` truncates the spectrum, the kind is "vertex" (a layer trades
    exactly the accuracy it bounds) or the analysis cannot hold one
    (:func:`detail.available`).
    """
    plain = [(k, None) for k in (KEEP_CANDIDATES if keep is None else (keep,))]
    if not layers or keep not in (None, 1.0) or kind == "vertex" or not detail.available(analysis):
        return plain
    return plain + [(1.0, detail.Layer(*layer)) for layer in detail.CANDIDATES]


def _step_for_proxy(proxy, target_proxy, lo=STEP_RANGE[0], hi=STEP_RANGE[1]):
    """Largest step whose Parseval error is at most ``target_proxy`` (bisection in log step)."""
    if proxy(lo) > target_proxy:
        return lo
    if proxy(hi) <= target_proxy:
        return hi
    return _log_bisect(lambda step: proxy(step) <= target_proxy, lo, hi, PROXY_BISECTIONS, PROXY_STEP_RTOL)


def _log_bisect(passes, lo, hi, iterations, rtol=None):
    """The last ``lo`` of a bisection in log scale of ``[lo, hi]``, where ``passes(lo)`` holds and ``passes(hi)`` not.

    Stops after ``iterations`` halvings, or once ``hi / lo < rtol``.
    """
    for _ in range(iterations):
        mid = np.sqrt(lo * hi)
        if passes(mid):
            lo = mid
        else:
            hi = mid
        if rtol is not None and hi / lo < rtol:
            break
    return lo


@transform.with_one_blas_thread
def encode_for_error(analysis, max_error, kind="rms", keep=None, progress=None, layers=True, rival=None):
    """Smallest container whose measured surface error is at most ``max_error``.

    Parameters
    ----------
    analysis : analysis.Analysis
        Made with ``keep_bases=True`` (otherwise each reconstruction re-solves the patches).
    max_error : float
        Bound on the relative surface error (fraction of the bbox diagonal).
    kind : {"rms", "hausdorff", "vertex"}
        Which figure is bounded: :func:`metrics.surface_error`'s ``rms`` or
        ``max``, or the RMS per-vertex displacement (:func:`metrics.vertex_rms`).
    keep : float or int, optional
        Fix the kept coefficients (and code no detail layer); by default each
        of :data:`KEEP_CANDIDATES` is tried (truncating the spectrum beats the
        dead zone alone near 1e-4 on smooth meshes), and the detail layers of
        :func:`candidates`, and the smallest file wins.
    progress : callable, optional
        Called with a short status string after each measurement.
    layers : bool
        Try detail layers (:mod:`spectralc.detail`; they need format version 3).
    rival : int or callable, optional
        Bytes of another mode's first file for the same bound: when this
        search's first file is more than :data:`SEPARATION` larger, it is
        returned unmeasured (``error`` None, no trials). A callable is asked
        with this search's first file's bytes, and returns those bytes or
        None (nothing to compare: measure as usual), as
        :meth:`PredictiveRival.bytes_to_beat` does.

    Returns
    -------
    RateControlResult
        ``trials`` lists the real measurements (usually one), each with its
        sample count and the RMS's relative standard error.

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
    from .metrics import FaceGeometry

    keeps = candidates(analysis, kind, keep, layers)
    reference = FaceGeometry(analysis.vertices, analysis.faces)
    # A layer's Parseval proxy is the plain file's: it only places the first step.
    proxies = {c: ParsevalError(analysis, c[0]) for c in keeps}
    estimates = {c: _Estimate(analysis, c, kind, reference, proxies[c]) for c in keeps}
    ratio = {c: _initial_ratio(c) for c in keeps}  # measured / estimated, learnt per candidate
    margin = 1.0 - SAFETY
    # ``under``: measured under the bound but inside the margin; better than failing.
    best, under, trials = None, None, []
    tried = set()  # (candidate, step) measured
    blobs = {}  # (candidate, step) -> container, as the search revisits steps
    rejected = set()  # candidates whose measurement flipped faces or broke MAX_TO_RMS
    spare = None  # the smallest of those within the bound, if nothing else is
    # Candidates whose vertices already break MAX_TO_RMS (set aside unmeasured; None: that rule is off).
    pruned = set() if kind == "rms" else None
    limited = set()  # layers whose search stopped under steps that flip faces (the next layer competes too)
    # More measurements only while none has met the bound (a mis-estimated maximum).
    while len(trials) < MAX_MEASUREMENTS or (best is None and len(trials) < 2 * MAX_MEASUREMENTS):
        aim = (1.0 - margin - ESTIMATE_SLACK) * max_error
        active = _active(analysis, keeps, rejected | (pruned or set()), limited)
        chosen = _smallest_candidate(analysis, active, estimates, proxies, ratio, aim, kind, blobs, pruned, limited)
        if any(c[1] is not None for c in set(_active(analysis, keeps, rejected | (pruned or set()), limited))
               - set(active)):
            continue  # a layer was set aside or flip-limited: the next layer competes before anything is chosen
        if chosen is None and pruned and pruned & set(active):
            continue  # the active ones were set aside: the next ones
        if chosen is None and pruned and best is None and under is None and spare is None:
            pruned = None  # nothing else qualifies: measure them after all, as spares
            continue
        if chosen is None or chosen[:2] in tried:
            break
        against = rival(len(chosen[2])) if callable(rival) and not trials else rival
        if against is not None and not trials and len(chosen[2]) > (1.0 + SEPARATION) * against:
            c, step, blob = chosen
            return RateControlResult(blob, step, c[0], None, ratio[c] * estimates[c].value(step), layer=c[1])
        tried.add(chosen[:2])
        c, step, blob = chosen
        estimate = estimates[c](step)
        samples, rse = verification_samples(analysis, estimate)
        if kind == "rms":
            margin = max(margin, CONFIDENCE_Z * np.sqrt(2.0) * rse)
        err = _measure(analysis, estimates[c].positions(step), samples, reference)
        if err["samples"] != samples:  # pymeshlab measured compare's count
            samples, rse = verification_samples(analysis, estimate, err["samples"])
        measured = _metric_value(err, kind)
        flipped = c[1] is not None and err["flipped"] > MAX_FLIPPED
        spiky = kind == "rms" and err["max"] > MAX_TO_RMS * err["rms"]
        if flipped or spiky:
            if spiky and not flipped and measured <= max_error and (spare is None or len(blob) < len(spare.blob)):
                spare = RateControlResult(blob, step, c[0], err, ratio[c] * _metric_value(estimate, kind),
                                          layer=c[1])
            rejected.add(c)
        predicted = ratio[c] * _metric_value(estimate, kind)
        k, layer = c
        trials.append({"keep": k, "layer": None if layer is None else vars(layer), "step": step, "bytes": len(blob),
                       "estimate": _metric_value(estimate, kind), "predicted": predicted, "measured": measured,
                       "samples": samples, "relative_se": rse, "flipped": err["flipped"],
                       "set_aside": c in rejected})
        if progress:
            what = f"keep {k:g}" if layer is None else f"detail alpha {layer.alpha:g}"
            progress(f"{what} step {step:.3g}: predicted {predicted:.3g}, measured {measured:.3g}")
        accepted = c not in rejected
        if accepted and measured <= (1.0 - margin) * max_error and (best is None or len(blob) < len(best.blob)):
            best = RateControlResult(blob, step, k, err, predicted, layer=layer)
        elif accepted and measured <= max_error and (under is None or len(blob) < len(under.blob)):
            under = RateControlResult(blob, step, k, err, predicted, layer=layer)
        # A flip-limited candidate's step cannot go coarser: a recalibrated search would find it again.
        if accepted and (ACCEPT_BELOW * max_error <= measured or estimates[c].flip_limited) \
                and measured <= (1.0 - margin) * max_error:
            break
        if np.isfinite(measured) and measured > 0:
            learnt = measured / max(_metric_value(estimate, kind), MIN_PROXY)
            if measured > max_error and c[1] is not None:
                # The estimate read this mesh low (a wavy open sheet: 2.4 times): the layers not measured
                # yet, which share the frames and the boundary corrections, start from the same miss,
                # not from their prior, or each spends one of the few measurements learning it.
                measured_ones = {candidate for candidate, _ in tried}
                for other in keeps:
                    if other[1] is not None and other not in measured_ones:
                        ratio[other] = max(ratio[other], _initial_ratio(other) * learnt / _initial_ratio(c))
            ratio[c] = learnt
    best = best or under or spare
    if best is None:
        measured = [t["measured"] for t in trials]
        raise ParameterError(f"could not reach a {kind} error of {max_error:g}"
                             + (f" (best measured {min(measured):.3g})" if measured else ""))
    best.trials = trials
    best.estimates = sum(len(e.evaluations) for e in estimates.values())
    return best


def _initial_ratio(candidate):
    """The measured / estimated ratio a candidate's search starts from (:data:`LAYER_INITIAL_RATIO` for a layer)."""
    return 1.0 if candidate[1] is None else LAYER_INITIAL_RATIO


def _active(analysis, keeps, rejected, limited=()):
    """The candidates worth a search now: one layer at a time, plain ones beside it only on small meshes.

    Layers are tried in :data:`detail.CANDIDATES` order, the next only once
    the previous was rejected, or beside it once the previous, a layer with
    a coarse base, is in ``limited`` (its search stopped under steps that
    flip faces: the same layer with its base at the step may go coarser). Above :data:`ALL_CANDIDATES_VERTICES` the
    plain candidates wait until every layer is rejected: each search costs
    reconstructions, and on the shared meshes above that size a layer was
    the smaller file at 3e-4 and below (bench/RESULTS.md, "Detail layer").
    """
    layers = []
    for c in keeps:
        if c[1] is not None and c not in rejected:
            layers.append(c)
            if c not in limited or c[1].base_step == 1.0:
                break
    plain = [c for c in keeps if c[1] is None and c not in rejected]
    if layers and analysis.n_vertices > ALL_CANDIDATES_VERTICES:
        return layers
    return plain + layers


def _smallest_candidate(analysis, keeps, estimates, proxies, ratio, aim, kind, blobs, pruned=None, limited=None):
    """``((keep, layer), step, blob)`` of the smallest file whose calibrated estimate is at most ``aim``, or None.

    The smallest file's candidate, if its vertex maximum breaks
    :data:`MAX_TO_RMS` (with :data:`PRUNE_SLACK`) against its calibrated
    RMS, is added to ``pruned`` (a set, or None to prune nothing) and the
    next smallest is looked at, as a measurement of it would have set it
    aside; a candidate searched alone may be set aside during its search
    (:data:`EARLY_PRUNE_BAND`), before it is coded. A layer whose search
    stopped under steps that flip faces (:attr:`_Estimate.flip_limited`) is
    added to ``limited`` (a set, if given).
    """
    def spiky(c, slack):
        def test(step):
            peak = estimates[c].vertex_max(step)
            return peak is not None and peak > (1.0 + slack) * MAX_TO_RMS * ratio[c] * estimates[c](step)["rms"]
        return test

    found = []
    for c in keeps:
        # Alone, a candidate is the one chosen: it may be set aside before its search ends.
        early = spiky(c, EARLY_PRUNE_SLACK) if pruned is not None and len(keeps) == 1 else None
        step = _search_estimate(estimates[c], proxies[c], aim / ratio[c], kind, early)
        if limited is not None and c[1] is not None and estimates[c].flip_limited:
            limited.add(c)
        if step is _SET_ASIDE:
            pruned.add(c)
        elif step is not None:
            if (c, step) not in blobs:
                blobs[c, step] = estimates[c].blob(step)
            found.append((c, step, blobs[c, step]))
    # The smallest is the one a measurement would set aside: the next one is chosen as it then would be.
    found.sort(key=lambda c: len(c[2]))
    while found and pruned is not None and spiky(found[0][0], PRUNE_SLACK)(found[0][1]):
        pruned.add(found.pop(0)[0])
    return found[0] if found else None


#: What :func:`_search_estimate` returns for a candidate its ``spiky`` test set aside.
_SET_ASIDE = "set aside"


def _search_estimate(estimate, proxy, target, kind, spiky=None):
    """Coarsest step whose estimated error is at most ``target``; None if unreachable.

    Each step comes from the Parseval error calibrated by the last estimate
    (their ratio varies slowly with the step, so this converges in one or
    two reconstructions), or from regula falsi when that leaves the bracket.
    ``spiky(step)``, if given, is asked once, at the first estimate within
    :data:`EARLY_PRUNE_BAND` of ``target`` whose closed-form max is above
    :data:`MAX_TO_RMS` times its RMS: True ends the search (``_SET_ASIDE``).
    """
    estimate.flip_limited = False
    # Below the step where quantization adds 2 % to the truncation error,
    # a finer step only costs bits: no search goes there.
    finest = _step_for_proxy(proxy, FLOOR_FACTOR * proxy.floor) if proxy.floor > 0 else STEP_RANGE[0]
    step = _step_for_proxy(proxy, target / INITIAL_RATIO[kind], lo=finest)
    below = above = None
    points = []
    backoffs = 0
    for _ in range(MAX_ESTIMATES):
        value = estimate.value(step)
        # Asked where the step's file is already coded (a layer's estimates mostly reuse a nearby
        # step's outlier vertices; coding one exactly for this test cost more than it saved).
        if spiky is not None and abs(value - target) <= EARLY_PRUNE_BAND * target and estimate.is_coded(step):
            if estimate(step)["max"] > MAX_TO_RMS * estimate(step)["rms"] and spiky(step):
                return _SET_ASIDE
            spiky = None  # asked once
        if not np.isfinite(value):
            # Set aside there (a layer that flips faces): no error to calibrate the proxy on, so
            # back off, or bisect towards the largest finite step below.
            above = (step, value) if above is None or step < above[0] else above
            backoffs = 0 if below is not None else backoffs + 1
            if step <= finest or backoffs > MAX_FLIP_BACKOFFS or (
                    below is not None and above[0] / below[0] < FLIP_STEP_RTOL):
                break
            step = float(np.sqrt(below[0] * above[0])) if below is not None else max(FLIP_BACKOFF * step, finest)
            continue
        points.append((np.log(step), np.log(max(value, MIN_PROXY))))
        if value <= target:
            below = (step, value) if below is None or step > below[0] else below
            if value >= (1.0 - ESTIMATE_TOLERANCE) * target or step >= STEP_RANGE[1]:
                break
        else:
            above = (step, value) if above is None or step < above[0] else above
            if step <= finest:
                break
        if above is not None and not np.isfinite(above[1]) and above[0] / below[0] < FLIP_STEP_RTOL:
            break  # just under the steps that flip: as coarse as this candidate goes
        calibrated = _step_for_proxy(proxy, target * proxy(step) / max(value, MIN_PROXY), lo=finest)
        inside = (below is None or calibrated > below[0]) and (above is None or calibrated < above[0])
        step = calibrated if inside else _next_step(below, above, points, target, finest)
        if step is None:
            break
    estimate.flip_limited = (above is not None and not np.isfinite(above[1])
                             and (below is None or below[1] < FLIP_LIMITED * target))
    return None if below is None else below[0]


def _next_step(below, above, points, target, finest):
    """A step to estimate when the calibrated Parseval step leaves the bracket.

    Regula falsi inside a bracket, else a secant (slope from the last two points).
    """
    if below is not None and above is not None:
        if above[0] / below[0] < PROXY_STEP_RTOL:
            return None
        x0, x1 = np.log(below[0]), np.log(above[0])
        y0, y1 = np.log(max(below[1], MIN_PROXY)), np.log(above[1])
        # Clipped: the error curve is flat where truncation dominates and
        # steep after, so an unclipped secant can crawl along one end.
        t = np.clip((np.log(target) - y0) / (y1 - y0), *REGULA_FALSI_CLIP) if np.isfinite(y1) and y1 > y0 else 0.5
        return float(np.exp(x0 + t * (x1 - x0)))
    slope = 1.0  # error grows about linearly with the step where quantization dominates
    if len(points) >= 2 and points[-1][0] != points[-2][0]:
        slope = float(np.clip((points[-1][1] - points[-2][1]) / (points[-1][0] - points[-2][0]), *SECANT_SLOPES))
    x, y = points[-1]
    step = float(np.exp(x + (np.log(target) - y) / slope))
    return float(np.clip(step, finest, STEP_RANGE[1]))


@transform.with_one_blas_thread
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
    predicted = INITIAL_RATIO[kind] * ParsevalError(analysis, keep)(hi)
    estimate = _Estimate(analysis, (keep, None), kind)
    samples, rse = verification_samples(analysis, estimate(hi))
    err = _measure(analysis, reconstruct(analysis, keep, hi), samples, estimate.reference)
    trial = {"keep": keep, "step": hi, "bytes": len(blob_hi), "measured": _metric_value(err, kind),
             "predicted": predicted, "samples": samples, "relative_se": rse}
    return RateControlResult(blob_hi, hi, keep, err, predicted, [trial])


#: Bisections of the predictive mode's grid step on the closed-form error
#: estimate, within a factor 2 of the step the theory gives (a factor 2 ** (1/128)).
GRID_BISECTIONS = 8
#: The predictive try gives up when its file on twice the theory's grid
#: (a lower bound of it) is within this many bits per vertex of the file to
#: beat: the search ends on a finer grid (horse at 7e-5: 1.41x the theory's
#: step, 1.15 bpv more than at 2x), so "auto" gives away at most this much
#: against a predictive file it did not search, and skips the search (3.5 s
#: CPU on horse) where it loses.
GIVE_UP_BPV = 1.0


#: Secant steps on the closed-form estimate that :func:`predictive_size_floor` takes
#: from the theory's grid (the predictive error is about proportional to the step).
FLOOR_SECANTS = 2
#: ... and how much coarser than the last secant step it codes its file: the
#: search's bisection lands within a fraction of a percent of the secant (the
#: estimate is not quite monotone in the step), and a coarser grid's file is smaller.
FLOOR_STEP_SLACK = 0.01
#: ... unless the last secant step missed its aim by more than this fraction:
#: then the grid error is not proportional to the step (fandisk, whose flat,
#: axis-aligned faces fall on some grids: misses of 13-28 % at 5e-5..1e-3,
#: where the bunny, horse and spot miss by 3.4 % at most), and no floor is given.
FLOOR_LINEARITY = 0.05
#: The floor is within this fraction above the first file where it is given
#: (at most 0.7 % over six shared meshes at 5e-5..1e-3): the margin of the
#: comparison that skips the search.
FLOOR_TOLERANCE = 0.01


def _predictive_estimate(mesh, step, reference):
    """:func:`metrics.displacement_error` and the vertex RMS of the predictive mode's positions on grid ``step``."""
    from .metrics import displacement_error, vertex_rms

    X = predictive.positions(mesh, step)
    return {**displacement_error(mesh.vertices, X, mesh.faces, reference=reference),
            "vertex_rms": vertex_rms(mesh.vertices, X)}


def predictive_size_floor(mesh, max_error, kind="rms", plan=None):
    """About the smallest first file :func:`encode_predictive_for_error` can find, for a fraction of its work.

    The first predictive search bisects its grid step on the closed-form
    estimate (about ten reconstructions and estimates). The estimate is about
    proportional to the step, so :data:`FLOOR_SECANTS` secant steps from the
    theory's grid find that step within a fraction of a percent; the file on
    a grid :data:`FLOOR_STEP_SLACK` coarser is then no larger than the first
    file, up to the estimate's wiggle. :func:`codec.encode` skips the
    predictive search when this floor is clearly larger than the spectral
    file (horse at the default bound: 0.3 s of CPU instead of 1.0).

    Parameters
    ----------
    mesh : analysis.Analysis or analysis.Ordered
    max_error : float
    kind : {"rms", "hausdorff", "vertex"}
    plan : Plan or sequence of Plan, optional
        :func:`predictive.coding_plans` of the mesh, when already made.

    Returns
    -------
    int or None
        Bytes; None where the estimate is zero (a lossless grid) or not
        proportional to the step (:data:`FLOOR_LINEARITY`).
    """
    from .metrics import FaceGeometry

    metric = {"rms": "rms", "hausdorff": "max", "vertex": "vertex_rms"}[kind]
    reference = FaceGeometry(mesh.vertices, mesh.faces)
    margin = 1.0 - SAFETY  # the first search's aim and first step
    aim = (1.0 - margin - ESTIMATE_SLACK) * max_error
    step = (1.0 - margin - ESTIMATE_SLACK) * _theory_step(max_error, kind)
    top = 2.0 * step  # the first step the search tries (the top of :func:`_grid_step`'s bracket)

    def estimate_at(step):
        return _predictive_estimate(mesh, step, reference)[metric]

    for i in range(FLOOR_SECANTS):
        estimate = estimate_at(step)
        if not estimate > 0:
            return None
        if i and abs(estimate / aim - 1.0) > FLOOR_LINEARITY:
            return None  # the error is not proportional to the step here: only the search knows
        step = float(np.clip(step * aim / estimate, *STEP_RANGE))
    # The search may stop anywhere up to ``top`` where the error grows slower than the step there
    # (a nearly flat sheet: its grid moves vertices within the surface, which the metric barely sees).
    if top > step and estimate_at(top) < (1.0 - FLOOR_LINEARITY) * aim * top / step:
        return None
    return len(predictive.encode(mesh, step=(1.0 + FLOOR_STEP_SLACK) * step, plan=plan))


#: A predictive size floor measured on :func:`analysis.basis_sample` and
#: scaled by the vertex counts must exceed the spectral file this many times
#: over to rule the predictive mode out without the whole mesh's floor. The
#: sample's patches are islands, whose borders predict worse (and whose
#: connectivity is not counted): the margin covers that either way.
SAMPLED_FLOOR_MARGIN = 1.5


class PredictiveRival:
    """The predictive mode's side of the choice between modes, worked out only as far as the choice needs.

    :func:`codec.encode` compares the spectral file with the predictive
    mode's first file (:func:`encode_predictive_for_error` with
    ``measure=False``). :func:`predictive_size_floor` answers most of those
    comparisons for a third of that search's work; the first file is found
    only when the floor cannot tell. On a mesh too big for all its bases in
    memory (:func:`analysis.basis_sample`), the floor of the sample answers
    first, when the spectral file is :data:`SAMPLED_FLOOR_MARGIN` times smaller
    (the 1M-vertex benchmark mesh: 2.7 s instead of 12).

    Parameters
    ----------
    mesh : analysis.Analysis
    max_error : float
    kind : {"rms", "hausdorff", "vertex"}
    """

    def __init__(self, mesh, max_error, kind="rms"):
        self.mesh, self.max_error, self.kind = mesh, max_error, kind
        self._plan = self._floor = self._sampled = None
        self._first = []

    @property
    def plan(self):
        """:func:`predictive.coding_plans` of the mesh, made once for every predictive search."""
        if self._plan is None:
            self._plan = predictive.coding_plans(self.mesh.faces, self.mesh.n_vertices)
        return self._plan

    @property
    def floor(self):
        """:func:`predictive_size_floor` of the whole mesh (made on first use), or None."""
        if self._floor is None:
            self._floor = [predictive_size_floor(self.mesh, self.max_error, self.kind, self.plan)]
        return self._floor[0]

    def _sampled_floor(self):
        """The floor of :func:`analysis.basis_sample`, scaled to the whole mesh; None without a sample."""
        if self._sampled is None:
            sample = basis_sample(self.mesh) if hasattr(self.mesh, "patches") else None
            floor = None if sample is None else predictive_size_floor(sample, self.max_error, self.kind)
            self._sampled = [None if floor is None else floor * self.mesh.n_vertices / sample.n_vertices]
        return self._sampled[0]

    def _far_larger(self, spectral_bytes):
        """Whether the sampled floor alone shows the first file far larger than ``spectral_bytes``."""
        sampled = self._sampled_floor()
        return sampled is not None and sampled > SAMPLED_FLOOR_MARGIN * (1.0 + SEPARATION) * (
            1.0 + FLOOR_TOLERANCE) * spectral_bytes

    def first(self):
        """The unmeasured first file (a :class:`RateControlResult`), or None if the mode cannot reach the bound."""
        if not self._first:
            try:
                self._first.append(encode_predictive_for_error(self.mesh, self.max_error, self.kind, measure=False,
                                                               plan=self.plan))
            except ParameterError:
                self._first.append(None)  # the spectral search says why, as it did
        return self._first[0]

    @property
    def found(self):
        """The first file if :meth:`first` found it already (else None, without searching)."""
        return self._first[0] if self._first else None

    def known_smaller_than(self, spectral_bytes):
        """Whether the first file is known, from the floor, to be at least ``spectral_bytes / (1 + SEPARATION)`` bytes.

        True means a spectral file of ``spectral_bytes`` is not
        :data:`SEPARATION` larger than the first predictive file: the floor
        is at most :data:`FLOOR_TOLERANCE` above that file.
        """
        if self._far_larger(spectral_bytes):
            return True
        return self.floor is not None and spectral_bytes <= (1.0 + SEPARATION) * self.floor / (1.0 + FLOOR_TOLERANCE)

    def clearly_larger(self, spectral_bytes):
        """Whether the first file is more than :data:`SEPARATION` larger than ``spectral_bytes``.

        From the floor when it is that much larger with
        :data:`FLOOR_TOLERANCE` to spare, else from the first file itself.
        """
        if self._far_larger(spectral_bytes):
            return True
        if self.floor is not None and self.floor > (1.0 + SEPARATION) * (1.0 + FLOOR_TOLERANCE) * spectral_bytes:
            return True
        first = self.first()
        return first is not None and len(first.blob) > (1.0 + SEPARATION) * spectral_bytes

    def bytes_to_beat(self, spectral_bytes):
        """:func:`encode_for_error`'s ``rival``: the first file's bytes.

        None when the floor says that ``spectral_bytes`` are not clearly larger.
        """
        if self.known_smaller_than(spectral_bytes):
            return None
        first = self.first()
        return None if first is None else len(first.blob)


def _theory_step(max_error, kind):
    """The grid step whose rounding alone has error ``max_error`` of ``kind``, in theory."""
    # A grid rounded to nearest moves a vertex by step/2 in RMS (three axes of step/√12).
    return {"rms": max_error / predictive.RMS_PER_STEP, "hausdorff": max_error, "vertex": 2.0 * max_error}[kind]


def encode_predictive_for_error(mesh, max_error, kind="rms", progress=None, beat=None, measure=True, start=None,
                                plan=None):
    """Smallest predictive file whose measured surface error is at most ``max_error``.

    The predictive mode (:mod:`spectralc.predictive`) under the same bound
    as :func:`encode_for_error`, kept the same way: the coarsest grid step
    whose closed-form estimate (:func:`metrics.displacement_error`) is under
    the bound with :data:`SAFETY` and :data:`ESTIMATE_SLACK` to spare is
    verified by one :func:`metrics.surface_error` measurement (with the
    confidence margin of its sampling noise); a miss, or a measurement under
    :data:`ACCEPT_BELOW` of the bound, recalibrates the estimate and searches
    again, and the smallest file under the bound wins.

    Parameters
    ----------
    mesh : analysis.Analysis or analysis.Ordered
    max_error : float
        Bound on the relative surface error.
    kind : {"rms", "hausdorff", "vertex"}
    progress : callable, optional
        Called with a short status text after each measurement.
    beat : int, optional
        Give up (return None) before any estimate when a lower bound of the
        file on twice the grid the theory gives (RMS ``step / √12``,
        :data:`predictive.RMS_PER_STEP`, less the margins), the coarsest the
        first search tries, is not smaller than this many bytes less
        :data:`GIVE_UP_BPV` (:func:`predictive.size_lower_bound`: the
        entropy of its residuals, 3-11 % under the file, without coding them).
    measure : bool
        False: return the first file the estimate finds, unmeasured
        (``error`` None, no trials), to compare with another mode's.
    start : RateControlResult, optional
        That unmeasured first file, from the same mesh and bound: the search
        starts from it instead of finding it again.
    plan : Plan or sequence of Plan, optional
        :func:`predictive.coding_plans` of the mesh, when already made.

    Returns
    -------
    RateControlResult or None
        With ``keep`` None (no coefficients) and ``step`` the grid step.
    """
    from .metrics import FaceGeometry

    if kind not in ERROR_KINDS:
        raise ParameterError(f"unknown error kind {kind!r} (use {', '.join(ERROR_KINDS)})")
    metric = {"rms": "rms", "hausdorff": "max", "vertex": "vertex_rms"}[kind]
    plan = predictive.coding_plans(mesh.faces, mesh.n_vertices) if plan is None else plan
    reference = FaceGeometry(mesh.vertices, mesh.faces)
    estimates = {}

    def estimate(step):
        if step not in estimates:
            estimates[step] = _predictive_estimate(mesh, step, reference)
        return estimates[step]

    ratio, margin = 1.0, 1.0 - SAFETY
    step = (1.0 - margin - ESTIMATE_SLACK) * _theory_step(max_error, kind)
    # The first search stays within [step / 2, 2 step] (:func:`_grid_step`): no file it finds is smaller than 2 step's.
    if beat is not None and (predictive.size_lower_bound(mesh, 2 * step, plan)
                             >= beat - GIVE_UP_BPV * mesh.n_vertices / 8):
        return None
    best, under, trials = None, None, []
    for _ in range(MAX_MEASUREMENTS):
        if start is not None and not trials:
            step, blob = start.step, start.blob
        else:
            aim = (1.0 - margin - ESTIMATE_SLACK) * max_error / ratio
            step = _grid_step(lambda s: estimate(s)[metric], aim, step, STEP_RANGE[0])
            if any(t["step"] == step for t in trials):
                break
            blob = predictive.encode(mesh, step=step, plan=plan)
        if not measure:
            return RateControlResult(blob, step, None, None, estimate(step)[metric])
        samples, rse = verification_samples(mesh, estimate(step))
        if kind == "rms":
            margin = max(margin, CONFIDENCE_Z * np.sqrt(2.0) * rse)
        err = _verify(mesh, predictive.positions(mesh, step), samples, reference)
        if err["samples"] != samples:
            samples, rse = verification_samples(mesh, estimate(step), err["samples"])
        measured, predicted = err[metric], ratio * estimate(step)[metric]
        trials.append({"keep": None, "step": step, "bytes": len(blob), "estimate": estimate(step)[metric],
                       "predicted": predicted, "measured": measured, "samples": samples, "relative_se": rse})
        if progress:
            progress(f"predictive step {step:.3g}: predicted {predicted:.3g}, measured {measured:.3g}")
        if measured <= (1.0 - margin) * max_error and (best is None or len(blob) < len(best.blob)):
            best = RateControlResult(blob, step, None, err, predicted)
        elif measured <= max_error and (under is None or len(blob) < len(under.blob)):
            under = RateControlResult(blob, step, None, err, predicted)
        if ACCEPT_BELOW * max_error <= measured <= (1.0 - margin) * max_error:
            break
        if np.isfinite(measured) and measured > 0:
            ratio *= measured / max(predicted, MIN_PROXY)
    best = best or under
    if best is None:
        raise ParameterError(f"could not reach a {kind} error of {max_error:g} in the predictive mode")
    best.trials = trials
    best.estimates = len(estimates)
    return best


def _grid_step(error_of, aim, step, finest):
    """Coarsest step with ``error_of`` at most ``aim``, bisected in log step within a factor 2 of ``step``.

    The error of a grid is about proportional to its step but not monotone
    (faces along the axes sit on the grid at some steps), so the bracket is
    bisected rather than rescaled.
    """
    lo, hi = max(step / 2, finest), step * 2
    while error_of(lo) > aim and lo > finest:
        lo = max(lo / 4, finest)
    if error_of(hi) <= aim:
        return float(hi)
    return float(_log_bisect(lambda step: error_of(step) <= aim, lo, hi, GRID_BISECTIONS))
