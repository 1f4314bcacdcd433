"""Bitstream stage: the codec's parameters and its own sections, assembled into a container.

The format is specified in ``docs/container.md``. This module owns what is
the format's business rather than a stage's: the parameters object
(:class:`Params`, the ``PARM`` section) with its explicit code tables and
limits, the kept-count table (``KEEP``), the probe-seed table (``SEED``) and
the basis checksum (``CHCK``, version 1). Stages that own a payload write and
read it themselves: connectivity (``CONN``), entropy (``GEOM``), outliers
(``OUTL``), the progressive layout (``BAND`` and the chunked ``GEOM`` of
version 2, :mod:`spectralc.progressive`); :func:`assemble` and
:func:`read_sections` put them together and take them apart in
:data:`SECTION_TAGS` order.

Every reader raises :class:`ContainerError` on a payload the writer cannot
have produced; every writer raises :class:`ParameterError` on values the
format cannot hold.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from . import connectivity, container, outliers, partition, varint
from .eigenbasis import probe_vectors, resolve_count
from .errors import ContainerError, ParameterError
from .quantization import Quantizer

#: The sections of each format version, in the order they are written. All are required.
#: Version 2 puts everything a partial decode needs before the band-ordered
#: geometry and the outlier corrections (applied only to a complete file) last.
SECTION_TAGS = {1: ("PARM", "CONN", "KEEP", "SEED", "GEOM", "CHCK", "OUTL"),
                2: ("PARM", "CONN", "KEEP", "SEED", "BAND", "GEOM", "OUTL")}
#: Version 3 is version 2 plus optional sections: its required sections are
#: version 2's, in the same order, and the optional ones follow them.
#: Version 4 is version 3 in the compact framing: the same sections in the
#: same order, but those whose payload is implied (:func:`implied_payload`)
#: are omitted, and PARM has its compact form (:func:`pack_params`).
SECTION_TAGS[3] = SECTION_TAGS[4] = SECTION_TAGS[2]
#: Optional sections (versions 3 and 4): tag -> the stage that owns its payload.
#: A stage adds its tag here; a file holds the tag only when the stage has
#: something to store (attributes, alternative geometry layers), and a file
#: with no optional section is written as version 2, byte for byte as before
#: (version 4: whether or not they are present). Each needs a one-byte code
#: in ``container.SECTION_CODES``.
#: They are written after the required sections in this dict's order; a
#: reader refuses a tag it does not know rather than silently drop data.
OPTIONAL_TAGS = {"PRED": "spectralc.predictive", "PNTS": "spectralc.predictive",
                 "SOLV": "spectralc.eigenbasis",
                 "UVSM": "spectralc.attributes.uv", "UVCO": "spectralc.attributes.uv",
                 "NRML": "spectralc.attributes.normals", "MATL": "spectralc.attributes.materials",
                 "COLR": "spectralc.attributes.color",
                 "DETL": "spectralc.detail", "DSTP": "spectralc.detail"}
#: Owners under this prefix are attributes (``describe`` splits their bytes out of the geometry's).
ATTRIBUTE_OWNER = "spectralc.attributes."
#: Sections a version-2 (or 3) prefix must hold whole before any geometry decodes.
PREFIX_TAGS = ("PARM", "CONN", "KEEP", "SEED", "BAND")

#: PARM's Laplacian byte. Explicit: a reordered tuple must never change the format.
LAPLACIAN_CODES = {"kirchhoff": 0, "tutte": 1}
LAPLACIAN_NAMES = {code: name for name, code in LAPLACIAN_CODES.items()}

#: Upper bounds on PARM's counts: far beyond any mesh this codec can solve, low
#: enough that a corrupted header cannot make the decoder allocate without bound.
MAX_VERTICES = 200_000_000
MAX_FACES = 400_000_000
#: Target vertices per patch: at least an edge, at most what a dense eigensolver takes.
PATCH_SIZE_RANGE = (2, 20000)

#: PARM's fixed part: n_vertices, n_faces, n_patches, patch_size (u32), Laplacian
#: code, flags (u8), 2 padding bytes, relative step, origin x y z, diagonal, keep
#: code (f64), length of the partitioner version string (u8). The string follows.
PARM_FIELDS = struct.Struct("<IIIIBBxxd3dddB")
#: PARM's flags byte: no flag is defined in version 1; writers write 0, readers ignore it.
PARM_FLAGS = 0
#: Version 4's compact PARM: varints n_vertices, n_faces, n_patches,
#: patch_size, then this form byte, then step and diagonal (f64), then the
#: optional fields its bits announce. Bits 0-1: the Laplacian code.
COMPACT_LAPLACIAN_MASK = 0x03
#: Form bits 2, 3, 4: origin x, y, z is stored (f64); else it is 0.
COMPACT_ORIGIN_BITS = (0x04, 0x08, 0x10)
#: Form bit 5: the keep code is stored (f64); else it is :data:`DEFAULT_KEEP`.
COMPACT_KEEP_BIT = 0x20
#: Form bit 6: the partitioner version string is stored (u8 length, ASCII); else it is empty.
#: A writer stores it exactly when it is not empty and the decoder runs METIS (``⌈n / patch_size⌉ > 1``).
COMPACT_METIS_BIT = 0x40
#: Form bits a reader refuses (reserved).
COMPACT_RESERVED_BITS = 0x80
#: The keep code a compact PARM implies when it stores none: every coefficient kept.
DEFAULT_KEEP = 1.0
_F64 = struct.Struct("<d")

#: One SEED record: patch index, first index of the eigenvalue cluster (u32), probe seed (u8).
SEED_RECORD = struct.Struct("<IIB")
SEED_COUNT = struct.Struct("<I")

#: CHCK: this many checksum sums, each over 3 probe fields (x, y, z).
CHECKSUM_PROBES = 2
#: Seed of the checksum's probe fields (:func:`eigenbasis.probe_vectors`).
CHECKSUM_SEED = 0x5EC7
#: Decoded positions whose checksum is off by more than this (× diagonal × √(3n + 1))
#: come from a different basis than the encoder's; round-off is ~1e-15.
CHECKSUM_RTOL = 1e-10


def check_laplacian(name):
    """``name`` if it is a codec operator (one of :data:`LAPLACIAN_CODES`), else :class:`ParameterError`."""
    if name not in LAPLACIAN_CODES:
        raise ParameterError(f"unknown codec Laplacian {name!r} (use {', '.join(LAPLACIAN_CODES)})")
    return name


def check_patch_size(patch_size):
    """``patch_size`` as an int within :data:`PATCH_SIZE_RANGE`, else :class:`ParameterError`."""
    lo, hi = PATCH_SIZE_RANGE
    if isinstance(patch_size, bool) or int(patch_size) != patch_size or not lo <= int(patch_size) <= hi:
        raise ParameterError(f"patch size must be between {lo} and {hi}, got {patch_size}")
    return int(patch_size)


def check_mesh_size(n_vertices, n_faces):
    """:class:`ParameterError` when the counts do not fit the format's limits."""
    if n_vertices > MAX_VERTICES or n_faces > MAX_FACES:
        raise ParameterError(f"mesh too large for the container format (at most {MAX_VERTICES} vertices "
                             f"and {MAX_FACES} faces)")


# --- PARM -------------------------------------------------------------------


@dataclass(frozen=True)
class Params:
    """The PARM section: what the decoder must know before it reads anything else.

    Attributes
    ----------
    n_vertices, n_faces, n_patches, patch_size : int
    laplacian : str
        A key of :data:`LAPLACIAN_CODES`.
    quantizer : Quantizer
        Its relative step and diagonal are PARM fields.
    origin : (3,) float array
        Bounding-box centre, subtracted before the transform.
    keep : float or int
        Kept coefficients per patch that the KEEP table is relative to
        (:func:`eigenbasis.parse_count`).
    metis : str
        The partitioner's version (the decoder re-runs it).
    """

    n_vertices: int
    n_faces: int
    n_patches: int
    patch_size: int
    laplacian: str
    quantizer: Quantizer
    origin: np.ndarray
    keep: object
    metis: str

    def as_dict(self):
        """The JSON-ready fields ``spectralc info`` prints."""
        return {"n_vertices": self.n_vertices, "n_faces": self.n_faces, "n_patches": self.n_patches,
                "patch_size": self.patch_size, "laplacian": self.laplacian, "step": self.quantizer.step,
                "origin": self.origin.tolist(), "diagonal": self.quantizer.diagonal, "keep": self.keep,
                "metis": self.metis}


def pack_params(params, version=container.FORMAT_VERSION):
    """PARM payload of :class:`Params` for a container of ``version``.

    The keep code is the fraction itself when in (0, 1], minus the count when
    it is a count (> 1). Version 4 writes the compact form: varint counts, and
    the origin components, keep code and partitioner version only when they
    are not implied (0, :data:`DEFAULT_KEEP`, no METIS run).
    """
    check_mesh_size(params.n_vertices, params.n_faces)
    keep_code = float(params.keep) if isinstance(params.keep, float) else -float(params.keep)
    metis = params.metis.encode("ascii")
    q = params.quantizer
    patch_size = check_patch_size(params.patch_size)
    laplacian = LAPLACIAN_CODES[check_laplacian(params.laplacian)]
    origin = np.asarray(params.origin, dtype=np.float64)
    if version != container.COMPACT_VERSION:
        return PARM_FIELDS.pack(params.n_vertices, params.n_faces, params.n_patches, patch_size, laplacian,
                                PARM_FLAGS, q.step, *origin, q.diagonal, keep_code, len(metis)) + metis
    form = laplacian
    tail = b""
    for bit, value in zip(COMPACT_ORIGIN_BITS, origin):
        if value != 0 or np.signbit(value):
            form |= bit
            tail += _F64.pack(value)
    if keep_code != DEFAULT_KEEP:
        form |= COMPACT_KEEP_BIT
        tail += _F64.pack(keep_code)
    if metis and runs_metis(params.n_vertices, patch_size):
        form |= COMPACT_METIS_BIT
        tail += bytes([len(metis)]) + metis
    return (varint.pack([params.n_vertices, params.n_faces, params.n_patches, patch_size]) + bytes([form])
            + _F64.pack(q.step) + _F64.pack(q.diagonal) + tail)


def runs_metis(n_vertices, patch_size):
    """Whether the decoder's partition calls METIS (``⌈n / P⌉ > 1``), so that the file must name its version."""
    return -(-n_vertices // patch_size) > 1


def unpack_params(payload, version=container.FORMAT_VERSION):
    """Inverse of :func:`pack_params` for a container of ``version``, range-checked: a :class:`Params`."""
    if version == container.COMPACT_VERSION:
        fields = _unpack_compact_params(bytes(payload))
    else:
        if len(payload) < PARM_FIELDS.size:
            raise ContainerError("parameter section is truncated")
        n, m, n_patches, patch_size, lap, _flags, step, ox, oy, oz, diag, keep_code, mlen = \
            PARM_FIELDS.unpack_from(payload)
        metis = payload[PARM_FIELDS.size : PARM_FIELDS.size + mlen].decode("ascii", "replace")
        fields = (n, m, n_patches, patch_size, lap, step, (ox, oy, oz), diag, keep_code, metis)
    n, m, n_patches, patch_size, lap, step, origin, diag, keep_code, metis = fields
    lo, hi = PATCH_SIZE_RANGE
    if n > MAX_VERTICES or m > MAX_FACES or n_patches > n or not lo <= patch_size <= hi:
        raise ContainerError("header counts are out of range (corrupted?)")
    if lap not in LAPLACIAN_NAMES:
        raise ContainerError(f"unknown Laplacian code {lap}")
    values = np.array([step, *origin, diag, keep_code])
    if not np.all(np.isfinite(values)) or step <= 0 or diag <= 0 or not _valid_keep_code(keep_code):
        raise ContainerError("header parameters are out of range (corrupted?)")
    keep = keep_code if keep_code > 0 else int(-keep_code)
    return Params(n, m, n_patches, patch_size, LAPLACIAN_NAMES[lap], Quantizer(step, diag),
                  np.array(origin, dtype=np.float64), keep, metis)


def _unpack_compact_params(payload):
    """The fields of a version-4 PARM, exactly as long as its form byte says."""
    pos, counts = 0, []
    for _ in range(4):
        value, shift = 0, 0
        while True:
            if pos >= len(payload) or shift > 35:
                raise ContainerError("parameter section is truncated or corrupted")
            byte = payload[pos]
            pos += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                break
        counts.append(value)
    if pos >= len(payload):
        raise ContainerError("parameter section is truncated")
    form = payload[pos]
    pos += 1
    if form & COMPACT_RESERVED_BITS:
        raise ContainerError(f"parameter section has reserved form bits set (0x{form:02x}; corrupted?)")
    n_floats = 2 + sum(bool(form & bit) for bit in (*COMPACT_ORIGIN_BITS, COMPACT_KEEP_BIT))
    if len(payload) < pos + 8 * n_floats:
        raise ContainerError("parameter section is truncated")
    floats = iter(struct.unpack_from(f"<{n_floats}d", payload, pos))
    pos += 8 * n_floats
    step, diag = next(floats), next(floats)
    origin = tuple(next(floats) if form & bit else 0.0 for bit in COMPACT_ORIGIN_BITS)
    keep_code = next(floats) if form & COMPACT_KEEP_BIT else DEFAULT_KEEP
    metis = ""
    if form & COMPACT_METIS_BIT:
        if pos >= len(payload) or pos + 1 + payload[pos] > len(payload):
            raise ContainerError("parameter section is truncated")
        metis = payload[pos + 1 : pos + 1 + payload[pos]].decode("ascii", "replace")
        pos += 1 + payload[pos]
    if pos != len(payload):
        raise ContainerError("parameter section has unexpected bytes at its end (corrupted?)")
    return (*counts, form & COMPACT_LAPLACIAN_MASK, step, origin, diag, keep_code, metis)


def check_patch_count(params, n_patches):
    """:class:`ContainerError` unless the decoder's partition has PARM's patch count (else METIS differs)."""
    if n_patches != params.n_patches:
        raise ContainerError(
            f"patch count mismatch ({n_patches} vs {params.n_patches}): "
            f"the file was written with pymetis {params.metis}, this is {partition.metis_version()}"
        )


def _valid_keep_code(code):
    """A fraction in (0, 1], or minus a whole count of at least 2: all :func:`pack_params` writes."""
    return 0 < code <= 1 or (code <= -2 and code == int(code))


# --- KEEP ---------------------------------------------------------------------


def target_counts(keep, sizes):
    """Per patch, the count KEEP deltas are relative to: :func:`eigenbasis.resolve_count` of ``keep``."""
    return np.array([resolve_count(keep, int(s)) for s in sizes], dtype=np.int64)


def pack_keep(counts, sizes, keep):
    """KEEP payload: per patch, ``count − target`` as a zigzag LEB128 varint."""
    return varint.pack(varint.zigzag(np.asarray(counts, dtype=np.int64) - target_counts(keep, sizes)))


def unpack_keep(payload, sizes, keep):
    """Kept counts per patch, checked to be within ``1..size``."""
    sizes = np.asarray(sizes, dtype=np.int64)
    counts = target_counts(keep, sizes) + varint.unzigzag(varint.unpack(payload, len(sizes), "kept-coefficient table"))
    if np.any(counts < 1) or np.any(counts > sizes):
        raise ContainerError("kept-coefficient table is corrupted")
    return counts


# --- SEED ---------------------------------------------------------------------


def pack_seeds(seed_dicts):
    """SEED payload: the count, then (patch, cluster start, seed) records in patch, start order."""
    rows = [(p, a, s) for p, d in enumerate(seed_dicts) for a, s in sorted(d.items())]
    return SEED_COUNT.pack(len(rows)) + b"".join(SEED_RECORD.pack(*r) for r in rows)


def unpack_seeds(payload, n_patches):
    """Inverse of :func:`pack_seeds`: one ``{cluster start: seed}`` dict per patch."""
    if len(payload) < SEED_COUNT.size:
        raise ContainerError("seed table is truncated")
    (count,) = SEED_COUNT.unpack_from(payload)
    if len(payload) != SEED_COUNT.size + count * SEED_RECORD.size:
        raise ContainerError("seed table is corrupted")
    seeds = [dict() for _ in range(n_patches)]
    for p, a, s in SEED_RECORD.iter_unpack(payload[SEED_COUNT.size :]):
        if p >= n_patches:
            raise ContainerError("seed table is corrupted")
        seeds[p][a] = s
    return seeds


# --- CHCK ---------------------------------------------------------------------


def checksum_probes(n, count=CHECKSUM_PROBES):
    """The ``(n, 3·count)`` probe fields: column ``3j + a`` is probe ``j`` on axis ``a``.

    A probe's column does not depend on how many are made, so the first
    ``count`` are those of all :data:`CHECKSUM_PROBES`.
    """
    return probe_vectors(n, 3 * count, CHECKSUM_SEED)


def pack_checksum(sums):
    """CHCK payload: the :data:`CHECKSUM_PROBES` sums as f64."""
    return np.asarray(sums, dtype="<f8").tobytes()


def verify_checksum(payload, X, params):
    """:class:`ContainerError` unless the centred reconstruction ``X`` reproduces the stored sums."""
    if len(payload) != 8 * CHECKSUM_PROBES:
        raise ContainerError("checksum section has the wrong length")
    check_probe_sums(np.frombuffer(payload, dtype="<f8"), X, params)


def check_probe_sums(expected, X, params):
    """:class:`ContainerError` unless ``X`` reproduces the first ``len(expected)`` checksum sums."""
    n, q = len(X), len(expected)
    R = checksum_probes(n, q).reshape(n, q, 3)
    got = np.einsum("nja,na->j", R, X)
    tol = CHECKSUM_RTOL * params.quantizer.diagonal * np.sqrt(3 * n + 1)
    if not np.all(np.abs(got - expected) <= tol):  # written so that a NaN fails too
        raise ContainerError(
            "decoded geometry fails its checksum: this machine rebuilt a different spectral basis "
            f"(file written with pymetis {params.metis})"
        )


# --- the container --------------------------------------------------------------


#: Version 4: the required sections a writer omits when their payload is
#: the one implied (:func:`implied_payload`); a reader puts it back.
IMPLIED_TAGS = ("KEEP", "SEED", "BAND", "GEOM", "OUTL")
#: The SEED payload with no override (a u32 count of 0).
NO_SEEDS = SEED_COUNT.pack(0)


def implied_payload(tag, params, geometry_elsewhere):
    """Version 4: the payload a file omits for ``tag``, or None if ``tag`` is never implied.

    Parameters
    ----------
    tag : str
    params : Params
        The file's PARM.
    geometry_elsewhere : bool
        The file has a PRED section: every one of :data:`IMPLIED_TAGS` is then
        empty (``predictive.EMPTY_SECTIONS``).

    Returns
    -------
    bytes or None
        KEEP: every kept count at its target (one zero byte per patch); SEED:
        no override; OUTL: no correction (:func:`outliers.pack` of nothing);
        BAND and GEOM: implied only in a file whose geometry is elsewhere.
    """
    if tag not in IMPLIED_TAGS:
        return None
    if geometry_elsewhere:
        return b""
    if tag == "KEEP":
        return bytes(params.n_patches)
    if tag == "SEED":
        return NO_SEEDS
    if tag == "OUTL":
        return _no_outliers()
    return None


_NO_OUTLIERS = []


def _no_outliers():
    if not _NO_OUTLIERS:
        _NO_OUTLIERS.append(outliers.pack(np.zeros(0, np.int64), np.zeros((0, 3), np.int64)))
    return _NO_OUTLIERS[0]


def assemble(payloads, version=container.FORMAT_VERSION):
    """Container bytes of ``{tag: payload}``, written in the :data:`SECTION_TAGS` order of ``version``.

    Optional sections (:data:`OPTIONAL_TAGS`) follow the required ones and
    turn a version-2 file into version 3; without any, nothing changes.
    Version 4 (the default) omits every section whose payload is implied
    (:func:`implied_payload`; PARM must be in its compact form) and puts a
    checkpoint after the last section a partial decode needs
    (:data:`PREFIX_TAGS`) when the file has a band table.
    """
    optional = [tag for tag in OPTIONAL_TAGS if tag in payloads]
    if optional and version != container.COMPACT_VERSION:
        if version not in (2, 3):
            raise ValueError(f"optional sections ({', '.join(optional)}) need format version 3 or 4")
        version = 3
    tags = SECTION_TAGS[version]
    if set(payloads) != set(tags) | set(optional):
        raise ValueError(f"the codec writes exactly the sections {', '.join(tags)} and known optional ones")
    ordered = {tag: payloads[tag] for tag in (*tags, *optional)}
    if version != container.COMPACT_VERSION:
        return container.pack(ordered, version)
    params = unpack_params(ordered["PARM"], version)
    stored = {tag: payload for tag, payload in ordered.items()
              if payload != implied_payload(tag, params, "PRED" in ordered)}
    prefix = [tag for tag in PREFIX_TAGS if tag in stored]
    checkpoints = prefix[-1:] if "BAND" in stored else []
    return container.pack(stored, version, checkpoints)


def add_sections(data, payloads):
    """Container bytes of ``data`` with the optional sections ``{tag: payload}`` added (version 3 or 4)."""
    version, sections, _ = read_sections(data)
    return assemble({**sections, **payloads}, version)


def read_sections(data, partial=False):
    """Version and sections of a verified container holding every section its version has.

    Parameters
    ----------
    data : bytes
    partial : bool
        Accept a version-2 (3, 4) file cut short after its :data:`PREFIX_TAGS`.

    Returns
    -------
    version : int
    sections : dict {tag: payload}
        Every required section, the implied ones of version 4 included. With
        ``partial``, a ``GEOM`` cut short holds the part that arrived.
    complete : bool
        Whether every section arrived whole.
    """
    version = container.version(data)
    if partial:
        sections, cut = container.unpack_prefix(data)
    else:
        sections, cut = container.unpack(data), None
    if version == container.COMPACT_VERSION:
        _restore_implied(sections, cut)
    if cut is not None:
        required = PREFIX_TAGS if version >= 2 else SECTION_TAGS[version]
        missing = [tag for tag in required if tag not in sections]
        if missing:
            if version == 1:
                raise ContainerError("file is truncated, and a version-1 file cannot be decoded from a prefix")
            if version == container.COMPACT_VERSION:
                if "PRED" in container.listed_tags(data):
                    raise ContainerError("file is truncated before the end of its predictive geometry (PRED), "
                                         "which has no prefix to decode")
                # One checkpoint verifies the prefix sections together, after the last of them.
                raise ContainerError(f"file is truncated before the end of its {missing[-1]} section, "
                                     "which even a partial decode needs")
            raise ContainerError(f"file is truncated before its {missing[0]} section, "
                                 "which even a partial decode needs")
        if cut[0] == "GEOM":
            sections["GEOM"] = cut[1]
        sections.setdefault("GEOM", b"")
    for tag in SECTION_TAGS[version]:
        if tag not in sections and cut is None:
            raise ContainerError(f"missing section {tag}")
    allowed = set(SECTION_TAGS[version]) | (set(OPTIONAL_TAGS) if version >= 3 else set())
    unknown = [tag for tag in sections if tag not in allowed]
    if unknown:
        raise ContainerError(f"unknown section {unknown[0]!r} in a version-{version} file "
                             "(written by a newer spectralc?)")
    return version, sections, cut is None


def _restore_implied(sections, cut):
    """Version 4: put back, in place and in :data:`SECTION_TAGS` order, the sections the writer omitted.

    In a prefix, an absent section is implied only when a section written
    after it arrived (sections are written in order), or when it is the
    section cut short.
    """
    if "PARM" not in sections:
        return
    params = unpack_params(sections["PARM"], container.COMPACT_VERSION)
    order = (*SECTION_TAGS[container.COMPACT_VERSION], *OPTIONAL_TAGS)
    arrived = [tag for tag in order if tag in sections or (cut is not None and tag == cut[0])]
    last = max((order.index(tag) for tag in arrived), default=-1)
    geometry_elsewhere = "PRED" in sections or (cut is not None and cut[0] == "PRED")
    restored = {}
    for position, tag in enumerate(order):
        implied = implied_payload(tag, params, geometry_elsewhere)
        if tag in sections:
            restored[tag] = sections[tag]
        elif implied is not None and (cut is None or position < last):
            restored[tag] = implied
    extra = {tag: payload for tag, payload in sections.items() if tag not in restored}
    sections.clear()
    sections.update(restored)
    sections.update(extra)


def reframe(data, version):
    """A complete version-2, 3 or 4 container rewritten in the framing of ``version`` (2 or 3, or 4).

    Every payload but PARM stays byte for byte; PARM changes form. A compact
    PARM names no partitioner version when the decoder runs no METIS, so a
    version-4 file reframed to version 2 has an empty one there.
    """
    old, sections, _ = read_sections(data)
    if old == 1 or version not in (2, 3, container.COMPACT_VERSION):
        raise ValueError("only versions 2, 3 and 4 share their sections")
    sections["PARM"] = pack_params(unpack_params(sections["PARM"], old), version)
    return assemble(sections, 2 if version == 3 else version)


def read_params(data, partial=False):
    """The parameter section of a container (with ``partial``, of a prefix), as a dict (for ``spectralc info``)."""
    sections = container.unpack_prefix(data)[0] if partial else container.unpack(data)
    return unpack_params(sections.get("PARM", b""), container.version(data)).as_dict()


def params_of(data):
    """The :class:`Params` of a complete container."""
    return unpack_params(container.unpack(data).get("PARM", b""), container.version(data))


def describe(data):
    """Header, parameters and section sizes of a container, as a JSON-ready dict.

    ``sections`` maps each section the file stores to its bytes in the file
    (payload and framing; version 4 omits implied sections, and they are not
    listed); ``container_bytes`` is the rest (the header, and version 4's
    checkpoint CRCs). ``geometry_bytes`` counts
    everything but the connectivity section and
    the attribute sections (container header, parameters, patch table,
    coefficients, checksum); ``attribute_bytes`` maps each attribute (``uv``,
    ``normals``, ``materials``: its owner in :data:`OPTIONAL_TAGS` under
    :data:`ATTRIBUTE_OWNER`) to the bytes of its sections.
    ``geometry_mode`` is "predictive" for a file with a PRED section, else "spectral".
    Vertices no face uses (the PNTS section, ``unreferenced_bytes``) are not
    surface: the bits per vertex are the rest of the file over PARM's
    (surface) vertex count.
    """
    version = container.version(data)
    sections = container.unpack(data)
    params = unpack_params(sections.get("PARM", b""), version)
    sizes = {tag: framed for tag, (_, _, framed) in container.layout(data).items()}
    n = max(params.n_vertices, 1)
    conn = sizes.get("CONN", 0)
    points = sizes.get("PNTS", 0)
    surface = len(data) - points
    attribute_bytes = {}
    for tag, size in sizes.items():
        if OPTIONAL_TAGS.get(tag, "").startswith(ATTRIBUTE_OWNER):
            name = OPTIONAL_TAGS[tag][len(ATTRIBUTE_OWNER):]
            attribute_bytes[name] = attribute_bytes.get(name, 0) + size
    geometry = surface - conn - sum(attribute_bytes.values())
    info = {
        "format_version": version,
        "bytes": len(data),
        "container_bytes": container.overhead(data),
        "sections": sizes,
        "connectivity_bytes": conn,
        "geometry_bytes": geometry,
        "attribute_bytes": attribute_bytes,
        "unreferenced_bytes": points,
        "bpv": 8 * surface / n,
        "geometry_bpv": 8 * geometry / n,
        "connectivity_bpv": 8 * conn / n,
        "attribute_bpv": {name: 8 * size / n for name, size in attribute_bytes.items()},
        "connectivity": connectivity.describe(sections["CONN"]) if "CONN" in sections else None,
        "geometry_mode": "predictive" if "PRED" in sections else "spectral",
    }
    info.update(params.as_dict())
    return info
