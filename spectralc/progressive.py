"""Progressive layout: the geometry ordered by frequency band across all patches, in chunks.

Format version 2 writes the quantized coefficients not patch by patch but
band by band (the bands of :func:`entropy.band_contexts`): first every
patch's mean, then the lowest frequencies of every patch, up to the highest.
Consecutive bands are grouped into *chunks*, each an entropy payload of its
own (with its own CRC of the decoded values), so a file cut anywhere after
its band table decodes: the chunks that arrived whole give their
coefficients, the others count as zero.

The ``BAND`` section, written before the geometry, holds what a partial
decode needs: each chunk's length and last band, the checksum of the
reconstruction the chunks received so far describe (so a rebuilt basis is
verified for a partial decode too), and the error energy left after each
chunk (so the decoder predicts its error by Parseval: for an orthonormal
basis the squared error is the energy of the coefficients it does not have,
plus the quantization error of those it has).

Examples
--------
>>> ranks = band_ranks(np.array([[0, 50, 100], [49, 99, 149], [1, 51, 101]]), 150)
>>> ranks.tolist()
[0, 1, 49]
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from . import entropy, varint
from .errors import ContainerError

#: Chunks are at least this many (estimated) bytes, so that their framing
#: (about 20 bytes each: an entropy payload's tag, CRC and last word, and a
#: BAND record) stays near 2 % of the geometry even on a 3,000-vertex mesh...
MIN_CHUNK_BYTES = 1000
#: ... and a large file is cut into at most this many (of about equal size).
MAX_CHUNKS = 16
#: BAND's fixed part: chunk count (u8), error energy before any chunk (f32).
TABLE_HEAD = struct.Struct("<Bf")
#: One BAND record after the varint lengths: last band rank (u8), error energy
#: left after the chunk (f32), cumulative checksum sum after the chunk (f64).
TABLE_RECORD = struct.Struct("<Bfd")


@dataclass(frozen=True)
class ChunkTable:
    """The ``BAND`` section.

    Attributes
    ----------
    last_ranks : (C,) int array
        Band rank (:func:`band_ranks`) of the last band in each chunk, increasing.
    lengths : (C,) int array
        Bytes of each chunk's entropy payload; the chunks follow each other in ``GEOM``.
    energy : float
        Squared error (in coefficient space) of a decode with no chunk.
    remaining : (C,) float array
        Squared error left once chunks ``0..j`` are in.
    probe_sums : (C,) float array
        Checksum sum (:func:`bitstream.checksum_probes`, probe 0) of the
        centred reconstruction from chunks ``0..j``.
    """

    last_ranks: np.ndarray
    lengths: np.ndarray
    energy: float
    remaining: np.ndarray
    probe_sums: np.ndarray

    @property
    def n_chunks(self):
        return len(self.lengths)


def band_ranks(contexts, n_contexts):
    """Progressive rank of each coefficient row: 0 for the patch means, then low to high frequency.

    Parameters
    ----------
    contexts : (N, 3) int array
        From :func:`entropy.band_contexts`; column 0 is the band.
    n_contexts : int

    Returns
    -------
    (N,) int array
        ``0`` for band 0, ``n_bands − band`` otherwise (band ``n_bands − 1``
        holds the lowest frequencies, band 1 the highest).
    """
    contexts = np.asarray(contexts, dtype=np.int64).reshape(-1, 3)
    n_bands = n_contexts // 3
    band = contexts[:, 0]
    return np.where(band == 0, 0, n_bands - band)


def plan_chunks(values, contexts, n_contexts, ranks):
    """Where to cut the band-ordered coefficients into chunks: the last rank of each chunk.

    Bands are grouped in rank order until a chunk holds at least
    ``max(MIN_CHUNK_BYTES, total / MAX_CHUNKS)`` estimated bytes; a short
    remainder joins the chunk before it.

    Parameters
    ----------
    values, contexts : (N, 3) int arrays
    n_contexts : int
    ranks : (N,) int array

    Returns
    -------
    (C,) int array
    """
    bits = entropy.estimate_bits(np.asarray(values).ravel(), np.asarray(contexts).ravel(), n_contexts)
    n_bands = n_contexts // 3
    band_bytes = bits.reshape(3, n_bands).sum(axis=0) / 8
    present = np.unique(ranks)
    rank_bytes = band_bytes[np.where(present == 0, 0, n_bands - present)]
    target = max(MIN_CHUNK_BYTES, rank_bytes.sum() / MAX_CHUNKS)
    last, filled = [], 0.0
    for rank, size in zip(present.tolist(), rank_bytes.tolist()):
        filled += size
        if filled >= target:
            last.append(rank)
            filled = 0.0
    if not last or last[-1] != present[-1]:
        if last and filled < target / 2:
            last[-1] = int(present[-1])
        else:
            last.append(int(present[-1]))
    return np.array(last, dtype=np.int64)


def chunk_of(ranks, last_ranks):
    """Chunk index of every row of rank ``ranks``."""
    return np.searchsorted(np.asarray(last_ranks), ranks, side="left")


def encode_chunks(values, contexts, n_contexts, chunks, n_chunks):
    """One entropy payload per chunk, of the rows (already in band order) that belong to it."""
    bounds = np.searchsorted(chunks, np.arange(n_chunks + 1))
    return [entropy.encode_integers(values[a:b].ravel(), contexts[a:b].ravel(), n_contexts)
            for a, b in zip(bounds[:-1], bounds[1:])]


def pack_table(table):
    """``BAND`` payload: the head, the chunk lengths as varints, then one record per chunk."""
    records = b"".join(TABLE_RECORD.pack(int(r), float(e), float(s))
                       for r, e, s in zip(table.last_ranks, table.remaining, table.probe_sums))
    return TABLE_HEAD.pack(table.n_chunks, table.energy) + varint.pack(table.lengths) + records


def unpack_table(payload, max_rank):
    """Inverse of :func:`pack_table`, checked: ranks increasing and within ``0..max_rank``."""
    if len(payload) < TABLE_HEAD.size:
        raise ContainerError("band table is truncated")
    n_chunks, energy = TABLE_HEAD.unpack_from(payload)
    records_at = len(payload) - n_chunks * TABLE_RECORD.size
    if n_chunks < 1 or records_at < TABLE_HEAD.size:
        raise ContainerError("band table is corrupted")
    lengths = varint.unpack(payload[TABLE_HEAD.size : records_at], n_chunks, "band table").astype(np.int64)
    rows = list(TABLE_RECORD.iter_unpack(payload[records_at:]))
    last_ranks = np.array([r[0] for r in rows], dtype=np.int64)
    remaining = np.array([r[1] for r in rows])
    sums = np.array([r[2] for r in rows])
    if (np.any(np.diff(last_ranks) <= 0) or last_ranks[-1] > max_rank or np.any(lengths < 5)
            or not np.all(np.isfinite(np.r_[energy, remaining, sums])) or energy < 0 or np.any(remaining < 0)):
        raise ContainerError("band table is corrupted")
    return ChunkTable(last_ranks, lengths, float(energy), remaining, sums)


def received_chunks(table, n_bytes):
    """How many chunks lie whole in the first ``n_bytes`` of the geometry section."""
    return int(np.searchsorted(np.cumsum(table.lengths), n_bytes, side="right"))


def decode_chunks(geometry, table, n_chunks, contexts, n_contexts, chunks):
    """Levels of the band-ordered rows from the first ``n_chunks`` chunks; rows of later chunks are 0.

    Parameters
    ----------
    geometry : bytes
        The ``GEOM`` section, or the part of it that arrived.
    table : ChunkTable
    n_chunks : int
        Chunks to decode (all must lie in ``geometry``).
    contexts : (N, 3) int array
        Contexts of the rows in band order.
    n_contexts : int
    chunks : (N,) int array
        Chunk of every row (:func:`chunk_of`).

    Returns
    -------
    (N, 3) int64 array
    """
    levels = np.zeros(contexts.shape, dtype=np.int64)
    bounds = np.searchsorted(chunks, np.arange(n_chunks + 1))
    offsets = np.r_[0, np.cumsum(table.lengths)]
    for j in range(n_chunks):
        a, b = bounds[j], bounds[j + 1]
        payload = geometry[offsets[j] : offsets[j + 1]]
        levels[a:b] = entropy.decode_integers(payload, contexts[a:b].ravel(), n_contexts).reshape(-1, 3)
    return levels


def predicted_rms(energy, weight, diagonal):
    """Predicted RMS vertex error relative to the bbox diagonal: ``√(energy / weight) / diagonal``.

    ``weight`` is the basis's total mass (``n`` for the orthonormal
    Kirchhoff basis, the sum of the degrees for Tutte's), so that Parseval's
    ``‖X − X̂‖²_M = Σ (c − ĉ)²`` becomes a mean over the vertices.
    """
    return float(np.sqrt(max(energy, 0.0) / max(weight, 1e-300)) / diagonal)
