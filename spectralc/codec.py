"""The codec façade: one settings object, ``encode`` and ``decode``.

The pipeline is connectivity → partition → transform → quantization →
entropy → container, in stages: :mod:`spectralc.analysis` (the expensive,
step-independent part), :mod:`spectralc.encoder` and
:mod:`spectralc.decoder`, :mod:`spectralc.bitstream` (the format's own
sections) and :mod:`spectralc.rate_control` (the search for a step and a kept
count). This module only decides, from :class:`Settings`, which of them runs.

Examples
--------
>>> import trimesh
>>> s = trimesh.creation.icosphere(3)
>>> result = encode(s.vertices, s.faces, Settings(step=1e-3))
>>> V, F = decode(result.blob)
>>> V.shape, F.shape, result.step
((642, 3), (1280, 3), 0.001)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import bitstream, rate_control
from .analysis import DEFAULT_PATCH_SIZE, analyse, decoder_order, split_unreferenced
from .decoder import decode
from .eigenbasis import parse_count
from .encoder import attach_points, encode_analysis, encode_predictive
from .errors import ParameterError
from .quantization import Quantizer, check_bits, check_step

# The dead-zone quantizer zeroes what does not pay for itself, so nothing is
# truncated up front by default: keeping everything has about half the
# maximum error of a truncated spectrum, for a few % more bytes.
DEFAULT_KEEP = 1.0
#: ``--speed`` presets, the patch size each encodes with (a patch costs its
#: size cubed to solve): their measured table is in bench/RESULTS.md.
SPEED_PATCH_SIZES = {"fast": 300, "default": DEFAULT_PATCH_SIZE, "small": 1000}
# With no step given, rate control finds the smallest file whose measured
# relative surface RMS error is at most this: Draco's default file (11 bits)
# sits at 6-7e-5 (bench/RESULTS.md, "Detail layer").
DEFAULT_MAX_ERROR = 7e-5
#: Default UV bound: every decoded texture coordinate within this fraction of
#: the UV range (the larger side of the UV bounding box) of the input's; the
#: grid is then as fine as a 12-bit one.
DEFAULT_UV_ERROR = 1.0 / 4096
#: What ``normals`` may ask: recompute them from the decoded geometry (nothing
#: stored but the fact), or keep the input's within ``normal_error`` degrees.
NORMALS_MODES = ("recompute", "keep")
#: Default angle bound of kept normals, in degrees.
DEFAULT_NORMAL_ERROR = 1.0
#: Default colour bound: RMS error of the decoded per-vertex colours at most
#: one level of an 8-bit channel, as a fraction of the colour range.
DEFAULT_COLOR_ERROR = 1.0 / 255
#: The Laplacians a file can be written with (the format's code table).
LAPLACIANS = tuple(bitstream.LAPLACIAN_CODES)
ERROR_KINDS = rate_control.ERROR_KINDS
#: Geometry modes: "auto" writes whichever of spectral and predictive
#: (:mod:`spectralc.predictive`, :func:`rate_control.encode_predictive_for_error`) is smaller under a ``max_error`` bound, and
#: spectral otherwise; the other two force one.
MODES = ("auto", "spectral", "predictive")

__all__ = ["Settings", "EncodeResult", "encode", "encode_bytes", "decode", "describe", "read_params",
           "DEFAULT_KEEP", "DEFAULT_MAX_ERROR", "DEFAULT_UV_ERROR", "DEFAULT_NORMAL_ERROR", "DEFAULT_COLOR_ERROR",
           "NORMALS_MODES",
           "DEFAULT_PATCH_SIZE", "LAPLACIANS", "ERROR_KINDS", "MODES"]

describe = bitstream.describe
read_params = bitstream.read_params


@dataclass(frozen=True)
class Settings:
    """Everything an encode can be asked for, checked once when it is made.

    At most one of ``step``, ``bits``, ``max_error``, ``target_bpv`` and
    ``target_size`` may be given. The default policy, the only one:

    * ``step`` or ``bits``: that quantization, ``keep`` (default
      :data:`DEFAULT_KEEP`) as given;
    * ``max_error``, ``target_bpv`` or ``target_size``: rate control searches
      the step, and the kept count too unless ``keep`` is given;
    * none of them: rate control for ``max_error =`` :data:`DEFAULT_MAX_ERROR`
      with ``keep =`` :data:`DEFAULT_KEEP`.

    Attributes
    ----------
    keep : float or int, optional
        Kept coefficients per patch: a fraction in (0, 1] (1 keeps all) or a
        whole count above 1 (:func:`eigenbasis.parse_count`).
    step : float, optional
        Quantization step relative to the bounding-box diagonal.
    bits : int, optional
        Quantization like a ``bits``-bit vertex grid over the longest bbox side.
    max_error : float, optional
        Rate control: the smallest file whose measured surface error (of
        ``error_kind``) is at most this fraction of the bbox diagonal.
    error_kind : {"rms", "hausdorff"}
        Which error ``max_error`` bounds, and the target modes minimise.
    target_bpv, target_size : float, int, optional
        Rate control: the least error in at most this many bits per vertex or bytes.
    speed : {"fast", "default", "small"}
        Preset for the patch size (:data:`SPEED_PATCH_SIZES`) when
        ``patch_size`` is not given: "fast" encoded horse and the bunny in
        about half the time for files 5–6 % larger, "small" took 1.6× the
        time for files 2–3 % smaller (bench/RESULTS.md).
    patch_size : int, optional
        Target vertices per patch (default: from ``speed``).
    laplacian : {"kirchhoff", "tutte"}
    workers : int, optional
        Processes for the eigendecompositions (default: all CPUs, or this
        process alone for a small mesh, :func:`transform.workers_for`).
    preserve_order : bool
        Decode with the input's vertex order (costs the permutation's bits).
    progressive : bool
        Write the band-ordered layout, whose every prefix decodes
        (:mod:`spectralc.progressive`), in format version 4; False writes the single-payload version 1
        (which has no attribute sections: attributes are then not kept).
    detail_layers : bool
        Let rate control try the detail layer (:mod:`spectralc.detail`), which
        trades accuracy along the surface for bits. The attribute stage turns
        it off for a mesh with UVs, whose texture would slide with the vertices.
    uv_error : float
        UV bound (:mod:`spectralc.attributes.uv`): every decoded texture
        coordinate is within this fraction of the UV range of the input's.
    uv_predictor : {"projection", "parallelogram", "multiprojection", "affine"}, optional
        How new UVs are predicted (:data:`spectralc.attributes.uv.PREDICTORS`);
        by default the encoder tries those of :data:`spectralc.attributes.uv.TRIED`
        and keeps the smallest (bench/RESULTS.md).
    normals : {"recompute", "keep"}
        Input normals: recomputed by the decoder from the decoded geometry
        (nothing stored), or coded within ``normal_error`` degrees.
    normal_error : float
        Angle bound of kept normals, in degrees.
    mode : {"auto", "spectral", "predictive"}
        Geometry coder (:data:`MODES`). "auto" tries the predictive mode
        only for a ``max_error`` bound (the default too) on a progressive
        file, and keeps it when its file is smaller; "predictive" takes
        ``max_error``, ``step`` (the grid step) or ``bits`` (Draco's grid).
    color_error : float
        Colour bound (:mod:`spectralc.attributes.color`): the RMS over
        vertices and channels of the decoded colours' error, as a fraction
        of the colour range (255 for 8-bit colours, 1 for floats).

    Examples
    --------
    >>> Settings().rate
    ('error', 7e-05)
    >>> Settings(target_bpv=3).keep is None, Settings(step=1e-3).keep
    (True, 1.0)
    """

    keep: object = None
    step: float | None = None
    bits: int | None = None
    max_error: float | None = None
    error_kind: str = "rms"
    target_bpv: float | None = None
    target_size: int | None = None
    speed: str = "default"
    patch_size: int | None = None
    laplacian: str = "kirchhoff"
    workers: int | None = None
    preserve_order: bool = False
    progressive: bool = True
    detail_layers: bool = True
    mode: str = "auto"
    uv_error: float = DEFAULT_UV_ERROR
    uv_predictor: str | None = None
    normals: str = "recompute"
    normal_error: float = DEFAULT_NORMAL_ERROR
    color_error: float = DEFAULT_COLOR_ERROR

    def __post_init__(self):
        modes = {"step": self.step, "bits": self.bits, "max_error": self.max_error,
                 "target_bpv": self.target_bpv, "target_size": self.target_size}
        chosen = [name for name, value in modes.items() if value is not None]
        if len(chosen) > 1:
            raise ParameterError(f"give only one of {', '.join(chosen)}")
        fields = {}
        if self.step is not None:
            fields["step"] = check_step(self.step)
        if self.bits is not None:
            fields["bits"] = check_bits(self.bits)
        if self.keep is not None:
            fields["keep"] = parse_count(self.keep, "keep")
        elif self.rate is None or not chosen:
            fields["keep"] = DEFAULT_KEEP
        if self.error_kind not in ERROR_KINDS:
            raise ParameterError(f"unknown error kind {self.error_kind!r} (use {', '.join(ERROR_KINDS)})")
        for name in ("target_bpv", "target_size"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ParameterError(f"{name.replace('_', '-')} must be positive, got {value}")
        if self.workers is not None and (int(self.workers) != self.workers or self.workers < 1):
            raise ParameterError(f"workers must be a whole number of at least 1, got {self.workers}")
        bitstream.check_laplacian(self.laplacian)
        if not (np.isfinite(self.uv_error) and 0 < self.uv_error < 0.5):
            raise ParameterError(f"uv-error must be a fraction of the UV range in (0, 0.5), got {self.uv_error}")
        if self.normals not in NORMALS_MODES:
            raise ParameterError(f"unknown normals mode {self.normals!r} (use {', '.join(NORMALS_MODES)})")
        if not (np.isfinite(self.normal_error) and 0 < self.normal_error < 90):
            raise ParameterError(f"normal-error must be an angle in degrees in (0, 90), got {self.normal_error}")
        if self.mode not in MODES:
            raise ParameterError(f"unknown geometry mode {self.mode!r} (use {', '.join(MODES)})")
        if self.mode == "predictive" and (self.target_bpv is not None or self.target_size is not None):
            raise ParameterError("the predictive mode takes max-error, step or bits, not a size target")
        if self.mode == "predictive" and not self.progressive:
            raise ParameterError("the predictive mode needs the progressive container (format version 3 or 4)")
        if not (np.isfinite(self.color_error) and 0 < self.color_error < 0.5):
            raise ParameterError(f"color-error must be a fraction of the colour range in (0, 0.5), "
                                 f"got {self.color_error}")
        if self.speed not in SPEED_PATCH_SIZES:
            raise ParameterError(f"unknown speed preset {self.speed!r} (use {', '.join(SPEED_PATCH_SIZES)})")
        patch_size = SPEED_PATCH_SIZES[self.speed] if self.patch_size is None else self.patch_size
        fields["patch_size"] = bitstream.check_patch_size(patch_size)
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    @property
    def rate(self):
        """What rate control aims at, ``(kind, value)`` with kind "error", "bpv" or "size"; None for a fixed step."""
        if self.step is not None or self.bits is not None:
            return None
        for kind, value in (("error", self.max_error), ("bpv", self.target_bpv), ("size", self.target_size)):
            if value is not None:
                return kind, value
        return "error", DEFAULT_MAX_ERROR


@dataclass
class EncodeResult:
    """What :func:`encode` wrote, chose and measured.

    Attributes
    ----------
    blob : bytes
        The container.
    keep : float or int
        Kept coefficients per patch (chosen by rate control or as given).
    step : float
        Quantization step relative to the bbox diagonal.
    vertices, faces : arrays
        The input in the decoder's vertex order (what a decoded file compares with).
    timings : dict
        Seconds per stage.
    rate_control : rate_control.RateControlResult or None
        The search's result (its measured ``error``, ``predicted`` error and
        ``trials``) when rate control ran.
    mode : {"spectral", "predictive"}
        The geometry coder the file holds (``keep`` is None in the predictive mode).
    mode_sizes : dict
        Bytes of the file each mode tried wrote (``mode="auto"`` under an
        error bound tries both; a predictive try that gave up early is absent).
        Where one mode's first file, found on its estimate, was more than
        :data:`rate_control.SEPARATION` larger than the other's, only the
        other was measured, and this is that unmeasured file's size; absent
        when the predictive size floor alone showed it
        (:class:`rate_control.PredictiveRival`).
    notes : list of str
        What the attribute coders want said (e.g. that normals are recomputed).
    ordered : analysis.Analysis or analysis.Ordered
        The mesh in decoder order the file codes (with its patches, in the
        spectral mode): what :mod:`spectralc.attributes` works from. None
        when vertices no face uses were added as a point cloud.
    """

    blob: bytes
    keep: object
    step: float
    vertices: np.ndarray
    faces: np.ndarray
    timings: dict = field(default_factory=dict)
    rate_control: object = None
    mode: str = "spectral"
    mode_sizes: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    ordered: object = None


def encode(vertices, faces, settings=None, progress=None, status=None):
    """Compress a triangle mesh as ``settings`` say.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    settings : Settings, optional
        Default: ``Settings()``.
    progress : callable, optional
        Called as ``progress(done, total)`` after each patch analysed.
    status : callable, optional
        Called with a short text after each rate-control measurement.
    Returns
    -------
    EncodeResult

    See Also
    --------
    spectralc.attributes.encode_mesh : the same for a :class:`~spectralc.formats.base.Mesh`, with its
        UVs, normals and materials.
    """
    settings = Settings() if settings is None else settings
    surface, surface_faces, unreferenced = split_unreferenced(vertices, faces)
    if unreferenced.size and len(surface_faces) and settings.progressive:
        result = encode(surface, surface_faces, settings, progress, status)
        indices = unreferenced if settings.preserve_order else None
        points = np.asarray(vertices, dtype=np.float64)[unreferenced]
        result.blob, result.vertices, result.faces = attach_points(result.blob, result.vertices, result.faces,
                                                                   points, indices)
        result.ordered = None  # the surface's numbering is no longer the file's
        return result
    if settings.mode == "predictive":
        return _encode_predictive(vertices, faces, settings, status)
    analysis = analyse(vertices, faces, settings.patch_size, settings.laplacian, settings.workers,
                       keep_bases="auto", progress=progress, preserve_order=settings.preserve_order)
    t = time.perf_counter()
    rate = settings.rate
    searched = rival = None
    both_modes = settings.mode == "auto" and rate is not None and rate[0] == "error" and settings.progressive
    if rate is None:
        if settings.bits is not None:
            step = Quantizer.from_bits(settings.bits, analysis.vertices).step
        else:
            step = settings.step
        keep, blob = settings.keep, encode_analysis(analysis, settings.keep, step,
                                                    progressive_layout=settings.progressive)
    else:
        kind, value = rate
        if kind == "error":
            layers = settings.progressive and settings.detail_layers
            if both_modes:
                # Both modes' first files come from their estimates: measure only the smaller when they
                # separate. The predictive one is found only when its size floor cannot tell.
                rival = rate_control.PredictiveRival(analysis, value, settings.error_kind)
                try:
                    searched = rate_control.encode_for_error(analysis, value, settings.error_kind, settings.keep,
                                                             progress=status, layers=layers,
                                                             rival=rival.bytes_to_beat)
                except ParameterError:
                    # The spectral search could not reach the bound; the predictive mode may.
                    chosen = _predictive_result(analysis, value, settings, status, rival, t, None)
                    if chosen is None:
                        raise
                    return chosen
                if searched.error is None:  # the predictive file is clearly the smaller
                    chosen = _predictive_result(analysis, value, settings, status, rival, t, len(searched.blob))
                    if chosen is not None:
                        return chosen
                    searched = None
            if searched is None:
                searched = rate_control.encode_for_error(analysis, value, settings.error_kind, settings.keep,
                                                         progress=status, layers=layers)
        else:
            max_bytes = int(value * analysis.n_vertices / 8) if kind == "bpv" else int(value)
            searched = rate_control.encode_for_size(analysis, max_bytes, settings.keep, progress=status,
                                                    kind=settings.error_kind)
        blob, step, keep = searched.blob, searched.step, searched.keep
        if not settings.progressive:  # the search wrote version 4; same levels, one payload
            blob = encode_analysis(analysis, keep, step, progressive_layout=False)
    timings = {**analysis.timings, ("rate control" if rate else "quantize+entropy"): time.perf_counter() - t}
    result = EncodeResult(blob, keep, step, analysis.vertices, analysis.faces, timings, searched,
                          mode_sizes={"spectral": len(blob)}, ordered=analysis)
    if rival is not None and rival.clearly_larger(len(blob)):
        if rival.found is not None:  # clearly larger: not measured (nor found, if its floor told)
            result.mode_sizes["predictive"] = len(rival.found.blob)
        return result
    if both_modes:
        t = time.perf_counter()
        other = rate_control.encode_predictive_for_error(analysis, rate[1], settings.error_kind, status,
                                                         beat=len(blob), start=rival.first(), plan=rival.plan)
        result.timings["predictive"] = time.perf_counter() - t
        if other is not None:
            result.mode_sizes["predictive"] = len(other.blob)
        if other is not None and len(other.blob) < len(blob):
            result.blob, result.keep, result.step, result.rate_control = other.blob, None, other.step, other
            result.mode = "predictive"
    return result


def _predictive_result(analysis, max_error, settings, status, rival, started, spectral_bytes):
    """:func:`encode`'s result when the predictive file is clearly the smaller: it alone is measured.

    None if the predictive mode cannot reach the bound after all. ``spectral_bytes`` is None when
    the spectral search found no file under the bound.
    """
    try:
        other = rate_control.encode_predictive_for_error(analysis, max_error, settings.error_kind, status,
                                                         start=rival.first(), plan=rival.plan)
    except ParameterError:
        return None
    timings = {**analysis.timings, "predictive": time.perf_counter() - started}
    sizes = {"predictive": len(other.blob)} if spectral_bytes is None else {"spectral": spectral_bytes,
                                                                             "predictive": len(other.blob)}
    return EncodeResult(other.blob, None, other.step, analysis.vertices, analysis.faces, timings, other,
                        "predictive", sizes, ordered=analysis)


def _encode_predictive(vertices, faces, settings, status):
    """:func:`encode` with ``mode="predictive"``: no spectral analysis at all."""
    t = time.perf_counter()
    mesh = decoder_order(vertices, faces, settings.patch_size, settings.laplacian, settings.preserve_order)
    timings = {"connectivity": time.perf_counter() - t}
    t = time.perf_counter()
    searched = None
    if settings.rate is None:
        blob, step = encode_predictive(mesh, step=settings.step, bits=settings.bits)
    else:
        searched = rate_control.encode_predictive_for_error(mesh, settings.rate[1], settings.error_kind, status)
        blob, step = searched.blob, searched.step
    timings["predictive"] = time.perf_counter() - t
    return EncodeResult(blob, None, step, mesh.vertices, mesh.faces, timings, searched, "predictive",
                        {"predictive": len(blob)}, ordered=mesh)


def encode_bytes(vertices, faces, **options):
    """Compress a triangle mesh into ``.spc`` container bytes (``spectralc.encode``).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    **options
        The fields of :class:`Settings`: ``keep``, ``step``, ``bits``,
        ``max_error``, ``error_kind``, ``target_bpv``, ``target_size``,
        ``speed``, ``patch_size``, ``laplacian``, ``workers``, ``preserve_order``, ``progressive``, ``mode``.
        With none of ``step``/``bits``/``max_error``/``target_*``, rate control
        keeps the surface RMS error under :data:`DEFAULT_MAX_ERROR`.

    Returns
    -------
    bytes

    Examples
    --------
    >>> import spectralc, trimesh
    >>> s = trimesh.creation.icosphere(3)
    >>> blob = spectralc.encode(s.vertices, s.faces, step=1e-3)
    >>> V, F = spectralc.decode(blob)
    >>> V.shape, F.shape
    ((642, 3), (1280, 3))
    """
    return encode(vertices, faces, Settings(**options)).blob
