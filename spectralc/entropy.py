"""Entropy coding of quantized spectral coefficients.

The coder gets integers together with a *context* per integer that the decoder
can compute by itself (a frequency band and an axis, see
:func:`band_contexts`). Every context gets one static model, fitted by the
encoder; the models' parameters and then the integers are coded with
``constriction``'s range coder.

Model
-----
Per context, whichever codes it smaller of a *discrete Gaussian*
``p(k) ∝ ρ^(k²)``, a discrete Laplace ``p(k) ∝ ρ^|k|`` or a rounded
continuous Laplace, on ``|k| <= R`` plus one escape symbol on each side, with
the context's median subtracted. On the meshes of ``bench/bench_entropy.py``
(``bench/results/entropy.md``) the payload came within 0.2 % of the ideal
code length of a Gaussian per band on bunny and horse (0.3–0.8 % on the
small fandisk and spot); an ideal Laplace-only model per band was 0.4–2.5 %
larger there, Cauchy 3–8 %, an adaptive categorical model 7.5–29 %, lzma
5–21 % and zstd 12–25 % (real sizes). A second shape parameter per band (generalised
Gaussian) gained < 0.1 %; conditioning y and z on ``|x|`` of the same
eigenvector lost (its extra models cost more than the 0.1–0.3 % it saves);
an oracle scale per patch and band would save 0.5–2 % (6–9 % on a 3-patch
mesh) before paying for its parameters, so it is not used.

A sparse context (the lowest bands hold one coefficient per patch) can reuse
the previous context's model for a ~2-bit flag instead of its own ~20 bits of
parameters.

Values with a large spread (the patch means, up to ~1e7) are split: the
``s`` low bits are coded raw and only ``value >> s`` goes through the model,
which keeps every table under 2,000 symbols with no measurable loss. A value
beyond ``±R`` codes the escape symbol and then its excess in Elias-gamma form,
so every int64 round-trips exactly.

Determinism
-----------
Encoder and decoder must build bit-identical probability tables, possibly on
different machines. Each table is therefore computed from a one-byte code with
dyadic constants and repeated multiplication only (IEEE-exact everywhere),
never with ``exp``/``erf`` whose last bit depends on the libm. A CRC32 of the
decoded values is stored too, so a corrupted payload or a mismatching coder
fails loudly instead of returning wrong integers.

Payload layout
--------------
``tag : u8 (=1)``, ``crc32 : u32 LE``, then the range coder's words
(u32 LE). The CRC covers the values (int64 LE, input order) and is seeded with
the CRC32 of the word-stream length in bytes (u64 LE). The coded stream holds,
in order, for the contexts that have values (in context order): flags
(family, has-median), shift deltas, code residuals against the previous
code + 16, the non-zero medians (Elias-gamma of their zigzag); then each
context's symbols; each shifted context's low bits; the escape excesses.
"""

from __future__ import annotations

import functools
import hashlib
import math
import zlib

import constriction
import numpy as np

from . import varint
from .errors import ContainerError, ParameterError

FORMAT_TAG = 1
# Weight of each escape symbol relative to the most probable symbol: an
# outlier costs ~18 bits plus its Elias-gamma excess, the others lose ~1e-5 bit.
ESCAPE_WEIGHT = 2.0**-18
# Tables extend until ρ^(R²) <= 2^-40, i.e. R² ε >= 28 (ε = 1 - ρ).
TAIL_EXPONENT = 28
# What a context's own model costs in the header (measured ~10-25 bits).
HEADER_BITS_ESTIMATE = 20
# Magnitudes beyond this are charged as this when fitting (they are rare).
FIT_MAX_MAGNITUDE = 1024
GAUSSIAN, LAPLACE, QUANTIZED_LAPLACE = 0, 1, 2
FAMILIES = (GAUSSIAN, LAPLACE, QUANTIZED_LAPLACE)
N_CODES = (256, 16 + 16 * 8, 16 + 16 * 8)  # per family; see model_table
N_SMALL_CODES = 16  # codes 0..15: ρ = 2^(c - 21), for contexts that are nearly all zero
MAX_VALUES = 2**31 - 1  # constriction indexes symbols with int32
RAW_CHUNK_BITS = 16  # raw bits go through Uniform models of at most 2^16 symbols
BANDS_PER_OCTAVE = 2
MAX_PATCH_LOG2 = 24  # band_contexts supports patches of up to 2^24 vertices

_INT64_MAX = np.uint64(2**63 - 1)


# --------------------------------------------------------------------------- bands


def band_contexts(patch_sizes, kept_counts, n_axes=3, bands_per_octave=BANDS_PER_OCTAVE):
    """Context (band, axis) of every kept coefficient, from patch sizes alone.

    The band of coefficient ``i`` of a patch of ``n`` vertices is ``0`` for
    ``i = 0`` (the patch mean) and ``1 + floor(B log2(n / i))`` otherwise. For
    a graph Laplacian ``λ_i`` grows about linearly with ``i / n``, so this is a
    band of ``log λ`` — it coded 0.1–0.3 % smaller than bins of the
    eigenvalues themselves on the bench meshes — and is computed with integers only: encoder and
    decoder agree exactly, whereas eigenvalues differ by round-off and could
    fall on either side of a bin edge.

    Parameters
    ----------
    patch_sizes : (P,) int array
        Vertices per patch.
    kept_counts : (P,) int array
        Coefficients kept per patch and axis (``1 <= k_p <= n_p``, or 0).
    n_axes : int
        Coordinates per coefficient (3 for x, y, z).
    bands_per_octave : {1, 2, 3, 4}
        Band resolution ``B``; 2 is the measured sweet spot on large meshes
        (1 and 4 both cost 0.2–0.5 % more; on a 3-patch mesh 1 was best).

    Returns
    -------
    contexts : (sum(kept_counts), n_axes) int64 array
        Row ``j`` belongs to the ``j``-th kept coefficient in patch order, then
        eigenvalue order; column ``a`` is the axis. ``contexts.ravel()`` lines
        up with ``coefficients.ravel()`` for coefficients stacked the same way.
    n_contexts : int

    Examples
    --------
    >>> ctx, n = band_contexts([4], [3], n_axes=1)
    >>> ctx.ravel().tolist(), n
    ([0, 5, 3], 50)
    """
    sizes = np.asarray(patch_sizes, dtype=np.int64).ravel()
    kept = np.asarray(kept_counts, dtype=np.int64).ravel()
    if sizes.shape != kept.shape:
        raise ParameterError("patch_sizes and kept_counts must have the same length")
    if bands_per_octave not in (1, 2, 3, 4):
        raise ParameterError("bands_per_octave must be 1, 2, 3 or 4")
    if np.any(kept < 0) or np.any(kept > sizes):
        raise ParameterError("each patch must keep between 0 and n coefficients")
    if sizes.size and sizes.max() >= 2 ** min(MAX_PATCH_LOG2, 62 // bands_per_octave):
        raise ParameterError("patch too large for band_contexts")
    n_bands = 2 + bands_per_octave * MAX_PATCH_LOG2
    starts = np.cumsum(kept) - kept
    index = np.arange(kept.sum(), dtype=np.int64) - np.repeat(starts, kept)
    n = np.repeat(sizes, kept)
    band = np.zeros(index.size, dtype=np.int64)
    ac = index > 0
    # floor(B log2(n/i)) = bitlen(n^B // i^B) - 1, exactly, in int64.
    ratio = n[ac] ** bands_per_octave // index[ac] ** bands_per_octave
    band[ac] = np.searchsorted(2 ** np.arange(63, dtype=np.int64), ratio, side="right")
    band = np.minimum(band, n_bands - 1)
    contexts = band[:, None] + n_bands * np.arange(n_axes, dtype=np.int64)[None, :]
    return contexts, n_bands * n_axes


# --------------------------------------------------------------------------- models


def model_table(family, code):
    """Probability weights of one model, from its family and one-byte code.

    Parameters
    ----------
    family : {0, 1, 2}
        ``GAUSSIAN`` (``p(k) ∝ ρ^(k²)``), ``LAPLACE`` (``p(k) ∝ ρ^|k|``) or
        ``QUANTIZED_LAPLACE``: a continuous Laplace rounded to integers, i.e.
        ``ρ^|k|`` with the zero bin's weight ``2√ρ / (1 + √ρ)`` instead of 1
        (fits the mostly-zero high bands better).
    code : int in [0, 256)
        Codes are ordered by increasing ``ρ``. Codes ``0..15`` mean
        ``ρ = 2^(code-21)`` (contexts that are nearly all zero); code
        ``16 + 16 e + (15 - m)`` means ``ρ = 1 - (16 + m) 2^-(e+5)`` with
        ``0 <= m < 16`` and ``0 <= e < 15`` (Gaussian: standard deviations up
        to ~128) or ``e < 8`` (Laplace: scales up to ~250).

    Returns
    -------
    weights : (2R + 3,) float64 array
        Unnormalised weights of the symbols ``-R-1 .. R+1``; the two ends are
        the escape symbols. Computed from dyadic constants by sequential
        multiplication only, so bit-identical on every machine.
    R : int
        Largest magnitude coded without escape (the table covers
        ``ρ^(R²)`` resp. ``ρ^R`` down to ``2^-40``).

    Examples
    --------
    >>> w, R = model_table(GAUSSIAN, 0)
    >>> R, w.size
    (1, 5)
    >>> w, R = model_table(LAPLACE, 16)  # ρ = 1/32
    >>> R, bool(w[R + 2] == 1 / 32)
    (29, True)
    """
    if family not in FAMILIES or not 0 <= code < N_CODES[family]:
        raise ParameterError("unknown entropy model")
    if code < N_SMALL_CODES:
        rho, R = 2.0 ** (code - 21), 1
        ratios = np.array([rho])
    else:
        e, m = divmod(code - N_SMALL_CODES, 16)
        m = 15 - m
        rho = 1.0 - (16 + m) * 2.0 ** -(e + 5)
        # ε R² (Gaussian) or ε R (Laplace) >= 28, ε = 1 - ρ, in integers.
        if family == GAUSSIAN:
            R = 1 + math.isqrt(TAIL_EXPONENT * 2 ** (e + 5) // (16 + m))
            # ρ^(k²) = ρ^((k-1)²) · ρ^(2k-1)
            ratios = np.multiply.accumulate(np.r_[rho, np.full(R - 1, rho * rho)])
        else:
            R = 1 + TAIL_EXPONENT * 2 ** (e + 5) // (16 + m)
            ratios = np.full(R, rho)
    side = np.r_[np.multiply.accumulate(ratios), min(ESCAPE_WEIGHT, rho)]
    center = 2.0 * math.sqrt(rho) / (1.0 + math.sqrt(rho)) if family == QUANTIZED_LAPLACE else 1.0
    return np.r_[side[::-1], center, side], R


@functools.lru_cache(maxsize=None)
def _model(family, code):
    """The constriction model and ``R`` of a model id (built once per process)."""
    weights, R = model_table(family, code)
    return constriction.stream.model.Categorical(weights, perfect=False), R


@functools.lru_cache(maxsize=1)
def _cost_matrix():
    """Bits to code magnitude ``k`` (row: ``family * 256 + code``), for fitting."""
    k = np.arange(FIT_MAX_MAGNITUDE + 1)
    cost = np.full((len(FAMILIES) * 256, k.size), 1e30)  # rows of codes a family lacks never win
    for family in FAMILIES:
        for code in range(N_CODES[family]):
            w, R = model_table(family, code)
            p = w[R + 1 :] / w.sum()  # magnitudes 0..R, then the escape
            bits = -np.log2(np.maximum(p, 2.0**-24))  # constriction's smallest probability
            escape_bits = bits[-1] + 6 + np.floor(np.log2(np.maximum(k - R, 1)))  # Elias-gamma
            cost[family * 256 + code] = np.where(k <= R, bits[np.minimum(k, R)], escape_bits)
    return cost


@functools.lru_cache(maxsize=1)
def _model_rows():
    """The rows of :func:`_cost_matrix` that are models (a family's codes), and their row numbers."""
    rows = np.array([family * 256 + code for family in FAMILIES for code in range(N_CODES[family])])
    return np.ascontiguousarray(_cost_matrix()[rows]), rows


def _magnitude_histogram(u):
    magnitude = np.minimum(np.abs(np.maximum(u, -FIT_MAX_MAGNITUDE)), FIT_MAX_MAGNITUDE)
    return np.bincount(magnitude, minlength=FIT_MAX_MAGNITUDE + 1)


#: Fits remembered per process (:func:`_fit_context`): rate control codes the
#: same coefficients or residuals several times (a chunk plan's estimate, then
#: the file; one candidate at several steps), a third of a small file's fits.
FIT_MEMORY = 4096


def _fit_context(x):
    """Model ``(median, shift, family, code)`` for the values ``x`` and its estimated bits.

    Remembered by the values' bytes (:data:`FIT_MEMORY`): the same values
    always get the same model, so this only saves the work.
    """
    key = (x.size, hashlib.blake2b(np.ascontiguousarray(x, dtype=np.int64).tobytes(), digest_size=16).digest())
    fit = _FITS.get(key)
    if fit is None:
        fit = _FITS[key] = _fit_values(x)
        if len(_FITS) > FIT_MEMORY:
            del _FITS[next(iter(_FITS))]  # the oldest
    return fit


_FITS = {}  # (size, digest of the values) -> _fit_values' result, oldest first


def _fit_values(x):
    median = int(np.clip(np.rint(_median(x.astype(np.float64))), -(2**62), 2**62))
    d = x - np.int64(median)  # wraps modulo 2^64 on extremes, which decoding undoes
    s = _shift_for(d)
    histogram = _magnitude_histogram(d >> np.int64(s))
    # Only the models, and only up to the largest magnitude present: the same
    # choice at a tenth of the work (most contexts hold small magnitudes).
    cost, rows = _model_rows()
    top = int(np.flatnonzero(histogram)[-1]) + 1 if histogram.any() else 1
    bits = cost[:, :top] @ histogram[:top]
    best = int(np.argmin(bits))
    return (median, s, *divmod(int(rows[best]), 256)), bits[best] + s * x.size


def _median(x):
    """``np.median`` of a float array, with its arithmetic (the middle value, or the mean of the two middle ones).

    numpy's own takes ~20 µs of overhead a call, more than the sort of a
    small context; this is the same double.

    Examples
    --------
    >>> bool(_median(np.array([3.0, 1.0, 2.0, 10.0])) == np.median([3.0, 1.0, 2.0, 10.0]))
    True
    """
    n = x.size
    part = np.partition(x, [(n - 1) // 2, n // 2]) if n > 2 else np.sort(x)
    if n % 2:
        return float(part[n // 2])
    return float((part[n // 2 - 1] + part[n // 2]) / 2.0)


def _quantile_90(x):
    """``np.quantile(x, 0.9)`` (its default "linear" method and its interpolation), for a float array.

    Examples
    --------
    >>> x = np.array([0.0, 4.0, 1.0, 9.0, 2.0, 7.0])
    >>> bool(_quantile_90(x) == np.quantile(x, 0.9))
    True
    """
    n = x.size
    virtual = (n - 1) * 0.9
    below = math.floor(virtual)
    above = min(below + 1, n - 1)
    part = np.partition(x, [below, above]) if n > 2 else np.sort(x)
    a, b = float(part[below]), float(part[above])
    t = virtual - below
    # numpy's _lerp: from the nearer end, so that t = 0 and t = 1 give a and b exactly.
    return b - (b - a) * (1 - t) if t >= 0.5 else a + (b - a) * t


def _context_bits(x, params):
    """Estimated bits of the values ``x`` under the model ``params``."""
    median, s, family, code = params
    u = (x - np.int64(median)) >> np.int64(s)
    return _cost_matrix()[family * 256 + code] @ _magnitude_histogram(u) + s * x.size


def _shift_for(d):
    """Raw low bits ``s`` so that 90 % of ``|d >> s|`` lie below 128.

    That leaves ``d >> s`` a spread of 40–80 (σ for Gaussian data, 2.3 b for
    Laplace data): tables stay small, and the raw bits cost < 1e-4 bit more
    than modelling them.
    """
    q90 = _quantile_90(np.abs(d.astype(np.float64)))
    return int(min(62, max(0, math.floor(math.log2(max(q90, 1.0))) - 6)))


# --------------------------------------------------------------------------- raw bits


def _encode_raw(encoder, x, n_bits):
    """Append the low ``n_bits`` (array or int, <= 64) of uint64 ``x`` as uniform symbols."""
    n_bits = np.broadcast_to(np.asarray(n_bits, dtype=np.int64), x.shape)
    for j in range(0, 64, RAW_CHUNK_BITS):
        width = np.clip(n_bits - j, 0, RAW_CHUNK_BITS)
        sel = width > 0
        if not sel.any():
            break
        chunk = (x[sel] >> np.uint64(j)) & ((np.uint64(1) << width[sel].astype(np.uint64)) - np.uint64(1))
        encoder.encode(chunk.astype(np.int32), constriction.stream.model.Uniform(), (1 << width[sel]).astype(np.int32))


def _decode_raw(decoder, n_bits, size):
    """Inverse of :func:`_encode_raw`: ``size`` uint64 values of ``n_bits`` bits each."""
    n_bits = np.broadcast_to(np.asarray(n_bits, dtype=np.int64), (size,))
    x = np.zeros(size, dtype=np.uint64)
    for j in range(0, 64, RAW_CHUNK_BITS):
        width = np.clip(n_bits - j, 0, RAW_CHUNK_BITS)
        sel = width > 0
        if not sel.any():
            break
        chunk = decoder.decode(constriction.stream.model.Uniform(), (1 << width[sel]).astype(np.int32))
        x[sel] |= chunk.astype(np.uint64) << np.uint64(j)
    return x


# --------------------------------------------------------------------------- header
#
# The per-context parameters are range coded too, with fixed models: flags
# and shifts cost ~2 bits instead of a byte. Codes are predicted as the
# previous code + 16 (the next band's σ is ~√2 larger, so ε halves: one step
# of e); the residuals are erratic in the sparse lowest bands, hence the
# heavy-tailed residual model (~7.8 bits a code on the bench meshes).

_FLAG_WEIGHTS = np.array([8.0, 8.0, 8.0, 1.0, 1.0, 1.0, 8.0])  # family + 3 * has_median, or REUSE_FLAG
REUSE_FLAG = 6
_SHIFT_DELTA_WEIGHTS = np.ldexp(1.0, -2 * np.abs(np.arange(-62, 63)))
_CODE_STEP = 16
_CODE_RESIDUAL_WEIGHTS = 1.0 / ((8.0 + np.abs(np.arange(-255, 256))) * np.sqrt(8.0 + np.abs(np.arange(-255, 256))))


@functools.lru_cache(maxsize=1)
def _header_models():
    return tuple(
        constriction.stream.model.Categorical(w, perfect=False)
        for w in (_FLAG_WEIGHTS, _SHIFT_DELTA_WEIGHTS, _CODE_RESIDUAL_WEIGHTS)
    )


def _encode_header(encoder, reuse, medians, shifts, families, codes):
    """Range-code the models of the non-empty contexts (bool / int64 arrays).

    Where ``reuse`` is set, only a flag is coded: the context has the model of
    the one before it.
    """
    flag_model, shift_model, code_model = _header_models()
    own = ~reuse
    flags = np.where(reuse, REUSE_FLAG, families + 3 * (medians != 0))
    encoder.encode(flags.astype(np.int32), flag_model)
    shifts, codes, medians = shifts[own], codes[own], medians[own]
    encoder.encode((np.diff(shifts, prepend=0) + 62).astype(np.int32), shift_model)
    predicted = np.minimum(np.r_[0, codes[:-1]] + _CODE_STEP, 255)
    encoder.encode((codes - predicted + 255).astype(np.int32), code_model)
    zigzag = varint.zigzag(medians[medians != 0]) + np.uint64(1)
    if zigzag.size:
        length = _bit_length(zigzag)
        encoder.encode((length - 1).astype(np.int32), constriction.stream.model.Uniform(64))
        _encode_raw(encoder, zigzag, length - 1)


def _decode_header(decoder, n_used):
    """Inverse of :func:`_encode_header`: a ``(median, shift, family, code)`` per context."""
    if n_used == 0:
        return []
    flag_model, shift_model, code_model = _header_models()
    flags = decoder.decode(flag_model, n_used).astype(np.int64)
    if flags[0] == REUSE_FLAG:
        raise ContainerError("entropy-coded section is corrupted (flags)")
    own = flags != REUSE_FLAG
    n_own = int(own.sum())
    shifts = np.cumsum(decoder.decode(shift_model, n_own).astype(np.int64) - 62)
    residuals = decoder.decode(code_model, n_own).astype(np.int64) - 255
    families = (flags[own] % 3).tolist()
    codes, previous = [], 0
    for r in residuals.tolist():
        previous = min(previous + _CODE_STEP, 255) + r
        codes.append(previous)
    if np.any(shifts < 0) or np.any(shifts > 62):
        raise ContainerError("entropy-coded section is corrupted (shift)")
    if any(not 0 <= c < N_CODES[f] for f, c in zip(families, codes)):
        raise ContainerError("entropy-coded section is corrupted (model code)")
    medians = [0] * n_own
    with_median = np.flatnonzero(flags[own] >= 3)
    if with_median.size:
        length = decoder.decode(constriction.stream.model.Uniform(64), with_median.size).astype(np.int64) + 1
        zigzag = _decode_raw(decoder, length - 1, with_median.size) | (np.uint64(1) << (length - 1).astype(np.uint64))
        for i, m in zip(with_median.tolist(), varint.unzigzag(zigzag - np.uint64(1)).tolist()):
            medians[i] = m
            if not 0 < abs(medians[i]) <= 2**62:
                raise ContainerError("entropy-coded section is corrupted (median)")
    own_params = iter(zip(medians, shifts.tolist(), families, codes))
    params = []
    for is_own in own.tolist():
        params.append(next(own_params) if is_own else params[-1])
    return params


# --------------------------------------------------------------------------- coder


def _check_contexts(contexts, n_contexts, size=None):
    ctx = np.asarray(contexts).ravel()
    if ctx.size and ctx.dtype.kind not in "iu":
        raise ParameterError("contexts must be integers")
    ctx = ctx.astype(np.int64)
    if size is not None and ctx.size != size:
        raise ParameterError("values and contexts must have the same length")
    if ctx.size > MAX_VALUES:
        raise ParameterError(f"at most {MAX_VALUES} values per payload")
    if ctx.size and (ctx.min() < 0 or ctx.max() >= n_contexts):
        raise ParameterError("contexts must lie in [0, n_contexts)")
    return ctx


def _group(ctx, n_contexts):
    """Permutation that sorts by context (stable) and the slice bounds of each context."""
    order = np.argsort(ctx, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(ctx, minlength=n_contexts))]
    return order, bounds


def encode_integers(values, contexts, n_contexts):
    """Entropy-code integers, each with a context the decoder also knows.

    Parameters
    ----------
    values : (N,) integer array
        Any int64 values; they round-trip exactly.
    contexts : (N,) integer array in ``[0, n_contexts)``
        Model selector per value, e.g. from :func:`band_contexts` (ravelled).
    n_contexts : int

    Returns
    -------
    bytes
        The payload; :func:`decode_integers` with the same ``contexts``
        returns ``values``.

    Examples
    --------
    >>> v = np.array([5, -1, 0, 0, 1 << 40])
    >>> c = np.array([0, 1, 1, 1, 0])
    >>> decode_integers(encode_integers(v, c, 2), c, 2).tolist() == v.tolist()
    True
    """
    vals = np.asarray(values).ravel()
    if vals.size and vals.dtype.kind not in "iu":
        raise ParameterError("values must be integers")
    if vals.dtype.kind == "u" and vals.size and vals.max() > _INT64_MAX:
        raise ParameterError("values must fit in int64")
    vals = vals.astype(np.int64)
    ctx = _check_contexts(contexts, n_contexts, vals.size)
    order, bounds = _group(ctx, n_contexts)
    grouped = vals[order]

    # A context may reuse the previous context's model when that codes it in
    # fewer bits than its own model plus the parameters' cost (sparse low bands).
    params, reuse = [], []
    used = np.flatnonzero(np.diff(bounds))
    for c in used:
        x = grouped[bounds[c] : bounds[c + 1]]
        own, own_bits = _fit_context(x)
        shared = bool(params) and _context_bits(x, params[-1]) <= own_bits + HEADER_BITS_ESTIMATE
        params.append(params[-1] if shared else own)
        reuse.append(shared)

    encoder = constriction.stream.queue.RangeEncoder()
    _encode_header(encoder, np.array(reuse, dtype=bool), *(np.array([p[k] for p in params], dtype=np.int64) for k in range(4)))
    low_parts, escapes = [], []
    for c, (median, s, family, code) in zip(used, params):
        model, R = _model(family, code)
        d = grouped[bounds[c] : bounds[c + 1]] - np.int64(median)
        u = d >> np.int64(s)
        symbols = np.clip(u, -R - 1, R + 1)
        encoder.encode((symbols + R + 1).astype(np.int32), model)
        if s:
            low_parts.append(((d & np.int64((1 << s) - 1)).astype(np.uint64), s))
        # Excess beyond the escape symbol, >= 0; ~u = -u-1 avoids overflow at -2^63.
        esc = np.abs(symbols) > R
        if esc.any():
            ue = u[esc]
            escapes.append(np.where(ue > 0, ue - (R + 1), ~ue - R).astype(np.uint64))
    for low, s in low_parts:
        _encode_raw(encoder, low, s)
    if escapes:
        excess1 = np.concatenate(escapes) + np.uint64(1)
        length = _bit_length(excess1)
        encoder.encode((length - 1).astype(np.int32), constriction.stream.model.Uniform(64))
        _encode_raw(encoder, excess1, length - 1)

    words = encoder.get_compressed().astype("<u4").tobytes()
    crc = _checksum(vals, len(words))
    return bytes([FORMAT_TAG]) + crc.to_bytes(4, "little") + words


def estimate_bits(values, contexts, n_contexts):
    """Estimated bits per context of :func:`encode_integers`, from the models it would fit.

    The parameters of each model are not counted (about
    :data:`HEADER_BITS_ESTIMATE` bits a context).

    Returns
    -------
    (n_contexts,) float array

    Examples
    --------
    >>> bits = estimate_bits([0, 0, 5, -7], [0, 0, 1, 1], 2)
    >>> bool(bits[1] > bits[0])
    True
    """
    vals = np.asarray(values, dtype=np.int64).ravel()
    ctx = _check_contexts(contexts, n_contexts, vals.size)
    order, bounds = _group(ctx, n_contexts)
    grouped = vals[order]
    bits = np.zeros(n_contexts)
    for c in np.flatnonzero(np.diff(bounds)):
        bits[c] = _fit_context(grouped[bounds[c] : bounds[c + 1]])[1]
    return bits


def decode_integers(payload, contexts, n_contexts):
    """Inverse of :func:`encode_integers`.

    Parameters
    ----------
    payload : bytes
    contexts : (N,) integer array in ``[0, n_contexts)``
        The same contexts the encoder got; they fix ``N``.
    n_contexts : int

    Returns
    -------
    (N,) int64 array

    Raises
    ------
    ContainerError
        The payload is truncated, corrupted or from another coder version.

    Examples
    --------
    >>> c = np.zeros(3, dtype=int)
    >>> decode_integers(encode_integers([7, 8, 9], c, 1), c, 1).tolist()
    [7, 8, 9]
    """
    buf = memoryview(bytes(payload))
    ctx = _check_contexts(contexts, n_contexts)
    if len(buf) < 5 or buf[0] != FORMAT_TAG:
        raise ContainerError("entropy-coded section is truncated or of an unknown version")
    order, bounds = _group(ctx, n_contexts)

    if (len(buf) - 5) % 4:
        raise ContainerError("entropy-coded section is truncated")
    crc = int.from_bytes(buf[1:5], "little")
    words = np.frombuffer(buf[5:], dtype="<u4").astype(np.uint32)
    decoder = constriction.stream.queue.RangeDecoder(words)
    used = np.flatnonzero(np.diff(bounds))
    try:
        header = _decode_header(decoder, used.size)
    except (ValueError, RuntimeError, OverflowError, AssertionError) as err:
        raise ContainerError(f"entropy-coded section is corrupted ({err})") from None
    params = [(c, s, (f, code), median) for c, (median, s, f, code) in zip(used, header)]

    grouped = np.empty(ctx.size, dtype=np.int64)
    escape_at = []
    try:
        for c, s, model_id, median in params:
            model, R = _model(*model_id)
            u = decoder.decode(model, int(bounds[c + 1] - bounds[c])).astype(np.int64) - (R + 1)
            grouped[bounds[c] : bounds[c + 1]] = u
            escape_at.append(np.flatnonzero(np.abs(u) > R) + bounds[c])
        for c, s, _, _ in params:
            if s:
                low = _decode_raw(decoder, s, int(bounds[c + 1] - bounds[c]))
                grouped[bounds[c] : bounds[c + 1]] = (grouped[bounds[c] : bounds[c + 1]] << np.int64(s)) | low.view(
                    np.int64
                )
        escape_at = np.concatenate(escape_at) if escape_at else np.zeros(0, dtype=np.int64)
        if escape_at.size:
            length = decoder.decode(constriction.stream.model.Uniform(64), escape_at.size).astype(np.int64) + 1
            excess1 = _decode_raw(decoder, length - 1, escape_at.size) | (np.uint64(1) << (length - 1).astype(np.uint64))
    except (ValueError, RuntimeError, OverflowError, AssertionError) as err:  # constriction reports invalid data so
        raise ContainerError(f"entropy-coded section is corrupted ({err})") from None
    if not decoder.maybe_exhausted():
        raise ContainerError("entropy-coded section is corrupted (trailing data)")

    if escape_at.size:
        _apply_escapes(grouped, escape_at, excess1 - np.uint64(1), ctx[order[escape_at]], params, n_contexts)
    for c, _, _, median in params:
        if median:
            grouped[bounds[c] : bounds[c + 1]] += np.int64(median)
    values = np.empty_like(grouped)
    values[order] = grouped
    if _checksum(values, len(buf) - 5) != crc:
        raise ContainerError("entropy-coded section is corrupted (checksum mismatch)")
    return values


def _apply_escapes(grouped, at, excess, esc_ctx, params, n_contexts):
    """Replace escape symbols (already shifted back) by their full value."""
    shift = np.zeros(n_contexts, dtype=np.int64)
    radius = np.zeros(n_contexts, dtype=np.int64)
    for c, s, model_id, _ in params:
        shift[c], radius[c] = s, _model(*model_id)[1]
    s, R = shift[esc_ctx], radius[esc_ctx].astype(np.uint64)
    low = grouped[at] & ((np.int64(1) << s) - 1)
    negative = (grouped[at] >> s) < 0
    magnitude = excess + np.where(negative, R, R + np.uint64(1))  # u, or ~u for negatives
    if np.any(magnitude > _INT64_MAX) or np.any(excess > _INT64_MAX):
        raise ContainerError("entropy-coded section is corrupted (escape overflow)")
    u = magnitude.astype(np.int64)
    u = np.where(negative, ~u, u)
    grouped[at] = (u << s) | low


def _checksum(values, n_word_bytes):
    """CRC32 of the values and of the coded length (so trailing bytes are caught too)."""
    return zlib.crc32(values.astype("<i8").tobytes(), zlib.crc32(n_word_bytes.to_bytes(8, "little")))


def _bit_length(x):
    """Bit length of uint64 values (1..64 for x >= 1), exactly."""
    powers = np.uint64(1) << np.arange(64, dtype=np.uint64)
    return np.searchsorted(powers, x, side="right").astype(np.int64)
