"""Fuzzing the decoder over mutated valid containers.

The property: ``spectralc.decode`` either returns finite arrays of the shapes
the container declares, or raises a :class:`spectralc.errors.SpectralcError`;
never another exception, never a hang, never an allocation out of proportion
to a few hundred bytes of input. Mutations that only hit the container's
CRCs are the easy half; most cases here mutate *inside* one section and
re-pack, so the CRCs are right and the section parsers (parameters,
connectivity, patch table, seeds, entropy coder, checksum) have to cope.
"""

import contextlib
import functools
import re
import resource
import signal
import struct
import time
import zlib

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import spectralc
from spectralc import bitstream, container
from spectralc.errors import ContainerError, SpectralcError

# A valid decode of the test mesh takes ~5 ms; a case ten times slower than a
# loaded machine can explain is a hang.
CASE_SECONDS = 2.0
# Address space a decode may add: the real content needs kilobytes.
MEMORY_HEADROOM = 1 << 30
TAGS = ("PARM", "CONN", "KEEP", "SEED", "GEOM", "CHCK", "OUTL")

FUZZ = settings(deadline=None, derandomize=True, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@functools.lru_cache(maxsize=None)
def valid_blob(version=1):
    """An icosphere in four patches: every section is small but not trivial.

    Version 1 (one geometry payload and CHCK) is what most cases mutate;
    the progressive layout's own sections (BAND, the chunked GEOM; ``version=2``
    writes today's version 4), its compact PARM and its prefixes have their cases at the end.
    """
    sphere = trimesh.creation.icosphere(subdivisions=1)
    return spectralc.encode(sphere.vertices, sphere.faces, keep=0.5, step=1e-4, patch_size=12, workers=1,
                            progressive=version == 2)


def pack_v1(sections):
    return container.pack(sections, version=1)


def valid_sections():
    return container.unpack(valid_blob())


class DecodeHang(Exception):
    """Raised by the alarm when one decode takes longer than CASE_SECONDS."""


def _raise_hang(signum, frame):
    raise DecodeHang(f"decode ran longer than {CASE_SECONDS} s")


def _address_space_in_use():
    status = open("/proc/self/status").read()
    return int(re.search(r"VmSize:\s+(\d+) kB", status).group(1)) * 1024


@contextlib.contextmanager
def bounded(seconds=CASE_SECONDS, headroom=MEMORY_HEADROOM):
    """Run a block under a wall-clock alarm and an address-space limit of ``headroom`` more bytes.

    An allocation beyond the limit raises MemoryError (not a SpectralcError,
    so the property fails) instead of swapping the machine; numpy's lazy
    ``np.empty`` counts too, which a resident-memory check would miss.
    """
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = _address_space_in_use() + headroom
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    previous = signal.signal(signal.SIGALRM, _raise_hang)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        signal.signal(signal.SIGALRM, previous)


def assert_decodes_or_rejects(blob, partial=False):
    """The fuzz property; returns ``"decoded"`` or ``"rejected"``."""
    start = time.perf_counter()
    try:
        with bounded():
            V, F = spectralc.decode(blob, workers=1, partial=partial)
    except SpectralcError:
        outcome = "rejected"
    else:
        outcome = "decoded"
        params = bitstream.unpack_params(container.unpack_prefix(blob)[0]["PARM"], container.version(blob)).as_dict()
        assert V.shape == (params["n_vertices"], 3)
        assert F.shape == (params["n_faces"], 3)
        assert np.all(np.isfinite(V))
        assert F.dtype.kind == "i" and (F.size == 0 or (F.min() >= 0 and F.max() < len(V)))
    elapsed = time.perf_counter() - start
    assert elapsed < CASE_SECONDS, f"{outcome} after {elapsed:.2f} s"
    return outcome


def fuzz_case(blob):
    return assert_decodes_or_rejects(blob)


# --- mutation strategies ----------------------------------------------------

_INTERESTING = [0, 1, 2, 0x7F, 0x80, 0xFF, 0xFFFF, 2**31 - 1, 2**31, 2**32 - 1, 10**8, 2**63, 2**64 - 1]
interesting_ints = st.one_of(st.sampled_from(_INTERESTING), st.integers(0, 2**64 - 1))
interesting_floats = st.one_of(
    st.sampled_from([0.0, -0.0, -1.0, 1e-300, 1e300, float("nan"), float("inf"), float("-inf")]),
    st.floats(allow_nan=True, allow_infinity=True),
)
position = st.integers(0, 1 << 16)  # taken modulo the length, so small values shrink well

byte_edit = st.one_of(
    st.tuples(st.just("flip"), position, st.integers(0, 7)),
    st.tuples(st.just("overwrite"), position, st.binary(min_size=1, max_size=8)),
    st.tuples(st.just("integer"), position, st.sampled_from([1, 2, 4, 8]), interesting_ints),
    st.tuples(st.just("truncate"), position),
    st.tuples(st.just("insert"), position, st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("delete"), position, st.integers(1, 16)),
)
byte_edits = st.lists(byte_edit, min_size=1, max_size=3)


def apply_edits(data, edits):
    """Apply byte-level edits in order; positions wrap around the current length."""
    out = bytearray(data)
    for op, pos, *args in edits:
        at = pos % (len(out) + 1)
        if op == "flip" and at < len(out):
            out[at] ^= 1 << args[0]
        elif op == "overwrite":
            out[at : at + len(args[0])] = args[0]
        elif op == "integer":
            width, value = args
            out[at : at + width] = (value & ((1 << (8 * width)) - 1)).to_bytes(width, "little")
        elif op == "truncate":
            del out[at:]
        elif op == "insert":
            out[at:at] = args[0]
        elif op == "delete":
            del out[at : at + args[0]]
    return bytes(out)


class _Pairs(list):
    """``(tag, payload)`` pairs that :func:`container.pack` takes like a dict, duplicates allowed."""

    def items(self):
        return list(self)


def pack_pairs(pairs):
    return pack_v1(_Pairs(pairs))


def varint(value):
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def varint_spans(payload, start, count):
    """``[(offset, length)]`` of ``count`` consecutive LEB128 varints from ``start``."""
    spans, pos = [], start
    for _ in range(count):
        end = pos
        while payload[end] & 0x80:
            end += 1
        spans.append((pos, end + 1 - pos))
        pos = end + 1
    return spans


def with_section(tag, payload, sections=None):
    sections = dict(valid_sections() if sections is None else sections)
    sections[tag] = payload
    return pack_v1(sections)


# --- the fuzz tests ---------------------------------------------------------


def test_the_unmutated_container_decodes():
    assert assert_decodes_or_rejects(valid_blob()) == "decoded"


@settings(FUZZ, max_examples=500)
@given(edits=byte_edits, fix_header_crc=st.booleans())
def test_raw_byte_mutations(edits, fix_header_crc):
    blob = bytearray(apply_edits(valid_blob(), edits))
    if fix_header_crc and len(blob) >= 20:
        struct.pack_into("<I", blob, 16, zlib.crc32(bytes(blob[:16])))
    fuzz_case(bytes(blob))


@settings(FUZZ, max_examples=1500)
@given(tag=st.sampled_from(TAGS), edits=byte_edits)
def test_mutations_inside_a_section_with_crcs_fixed(tag, edits):
    payload = valid_sections()[tag]
    fuzz_case(with_section(tag, apply_edits(payload, edits)))


section_layout_change = st.one_of(
    st.tuples(st.just("drop"), st.sampled_from(TAGS)),
    st.tuples(st.just("duplicate"), st.sampled_from(TAGS)),
    st.tuples(st.just("swap-payloads"), st.sampled_from(TAGS), st.sampled_from(TAGS)),
    st.tuples(st.just("rename"), st.sampled_from(TAGS), st.sampled_from(["XXXX", "parm", "\0\0\0\0", *TAGS])),
    st.tuples(st.just("add"), st.sampled_from(["XTRA", "PARM"]), st.binary(max_size=32)),
    st.tuples(st.just("reverse")),
)


@settings(FUZZ, max_examples=300)
@given(changes=st.lists(section_layout_change, min_size=1, max_size=3))
def test_section_layout_changes(changes):
    pairs = list(valid_sections().items())
    for op, *args in changes:
        tags = [t for t, _ in pairs]
        if op == "drop" and args[0] in tags:
            pairs.pop(tags.index(args[0]))
        elif op == "duplicate" and args[0] in tags:
            pairs.append(pairs[tags.index(args[0])])
        elif op == "swap-payloads" and args[0] in tags and args[1] in tags:
            i, j = tags.index(args[0]), tags.index(args[1])
            pairs[i], pairs[j] = (pairs[i][0], pairs[j][1]), (pairs[j][0], pairs[i][1])
        elif op == "rename" and args[0] in tags:
            i = tags.index(args[0])
            pairs[i] = (args[1], pairs[i][1])
        elif op == "add":
            pairs.append(tuple(args))
        elif op == "reverse":
            pairs.reverse()
    fuzz_case(pack_pairs(pairs))


PARM_FIELD_KINDS = "".join(kind * int(count or 1) for count, kind in re.findall(r"(\d*)([a-wyzA-Z?])", bitstream.PARM_FIELDS.format))


@settings(FUZZ, max_examples=400)
@given(field=st.integers(0, len(PARM_FIELD_KINDS) - 1),
       integer=interesting_ints, real=interesting_floats)
def test_parameter_fields(field, integer, real):
    """Each field of PARM set to an extreme value (the section's own layout, CRCs right)."""
    payload = valid_sections()["PARM"]
    values = list(bitstream.PARM_FIELDS.unpack_from(payload))
    kind = PARM_FIELD_KINDS[field]
    if kind == "d":
        values[field] = real
    else:
        values[field] = integer & ((1 << (8 * struct.calcsize(kind))) - 1)
    head = bitstream.PARM_FIELDS.pack(*values)
    fuzz_case(with_section("PARM", head + payload[bitstream.PARM_FIELDS.size:]))


CONN_HEADER_FIELDS = 5  # n_vertices n_faces n_eb_components n_eb_triangles n_fallback_components


@settings(FUZZ, max_examples=300)
@given(field=st.integers(0, CONN_HEADER_FIELDS - 1), value=interesting_ints, also_in_parm=st.booleans())
def test_connectivity_header_counts(field, value, also_in_parm):
    """A count in CONN's header replaced; with ``also_in_parm`` PARM agrees, so the cross-check passes."""
    value %= 1 << 31  # the reader rejects larger counts outright; below that is the interesting part
    sections = valid_sections()
    conn = sections["CONN"]
    at, length = varint_spans(conn, 6, CONN_HEADER_FIELDS)[field]
    sections = dict(sections, CONN=conn[:at] + varint(value) + conn[at + length:])
    if also_in_parm and field < 2:
        parm = bytearray(sections["PARM"])
        struct.pack_into("<I", parm, 4 * field, value)
        sections["PARM"] = bytes(parm)
    fuzz_case(pack_v1(sections))


seed_rows = st.lists(st.tuples(st.integers(0, 6), st.integers(0, 60), st.integers(0, 255)), max_size=8)


@settings(FUZZ, max_examples=300)
@given(deltas=st.lists(st.integers(-(2**40), 2**40), min_size=0, max_size=6), seeds=seed_rows,
       which=st.sampled_from(["KEEP", "SEED", "both"]))
def test_patch_tables(deltas, seeds, which):
    """Well-formed but wrong kept-count (KEEP) and probe-seed (SEED) tables."""
    sections = dict(valid_sections())
    if which in ("KEEP", "both"):
        sections["KEEP"] = b"".join(varint(2 * d if d >= 0 else -2 * d - 1) for d in deltas)  # zigzag
    if which in ("SEED", "both"):
        sections["SEED"] = struct.pack("<I", len(seeds)) + b"".join(struct.pack("<IIB", *r) for r in seeds)
    fuzz_case(pack_v1(sections))


@settings(FUZZ, max_examples=200)
@given(sums=st.lists(interesting_floats, min_size=0, max_size=4))
def test_checksum_section(sums):
    blob = with_section("CHCK", struct.pack(f"<{len(sums)}d", *sums))
    expected = np.frombuffer(valid_sections()["CHCK"], "<f8")
    outcome = fuzz_case(blob)
    # A checksum that is not the encoder's must not pass.
    assert outcome == "rejected" or (len(sums) == len(expected) and np.allclose(sums, expected, rtol=1e-9))


# --- targeted: a huge declaration in a tiny file ----------------------------


def _parm_with(**fields):
    names = {"n_vertices": 0, "n_faces": 4, "n_patches": 8}
    parm = bytearray(valid_sections()["PARM"])
    for name, value in fields.items():
        struct.pack_into("<I", parm, names[name], value)
    return bytes(parm)


def _conn_with(field, value):
    conn = valid_sections()["CONN"]
    at, length = varint_spans(conn, 6, CONN_HEADER_FIELDS)[field]
    return conn[:at] + varint(value) + conn[at + length:]


HUGE = 10**8
HUGE_DECLARATIONS = {
    "parm-vertices": {"PARM": _parm_with(n_vertices=HUGE)},
    "parm-faces": {"PARM": _parm_with(n_faces=HUGE)},
    "parm-patches": {"PARM": _parm_with(n_patches=HUGE)},
    "parm-and-conn-faces": {"PARM": _parm_with(n_faces=HUGE), "CONN": _conn_with(1, HUGE)},
    "conn-triangles": {"CONN": _conn_with(3, HUGE)},
    "keep-delta": {"KEEP": varint(2 * HUGE) * 4},
    "seed-count": {"SEED": struct.pack("<I", 2**32 - 1)},
    "geometry-count": {"GEOM": valid_sections()["GEOM"][:1] + b"\xff" * 64},
}


@pytest.mark.parametrize("name", sorted(HUGE_DECLARATIONS))
def test_huge_declaration_fails_fast(name):
    blob = pack_v1(dict(valid_sections(), **HUGE_DECLARATIONS[name]))
    start = time.perf_counter()
    with bounded(), pytest.raises(ContainerError):
        spectralc.decode(blob, workers=1)
    assert time.perf_counter() - start < 0.5


def test_consistent_huge_vertex_count_is_rejected_without_allocating():
    blob = pack_v1(dict(valid_sections(), PARM=_parm_with(n_vertices=HUGE), CONN=_conn_with(0, HUGE)))
    start = time.perf_counter()
    with bounded(), pytest.raises(ContainerError):
        spectralc.decode(blob, workers=1)
    assert time.perf_counter() - start < 0.5


def test_checksum_of_odd_length_is_a_container_error():
    with pytest.raises(ContainerError):
        spectralc.decode(with_section("CHCK", valid_sections()["CHCK"][:-1]), workers=1)


def test_nan_checksum_is_rejected():
    with pytest.raises(ContainerError):
        spectralc.decode(with_section("CHCK", struct.pack("<2d", np.nan, np.nan)), workers=1)


# --- version 4 (the progressive layout in the compact framing): the compact PARM, -----
# --- the band table, the chunks, and every prefix ---------------------------------------

V4_TAGS = ("PARM", "BAND", "GEOM")


def v4_sections():
    """The sections the progressive file stores (the implied ones omitted)."""
    blob = valid_blob(2)
    assert container.version(blob) == 4
    return container.unpack(blob)


@settings(FUZZ, max_examples=600)
@given(tag=st.sampled_from(V4_TAGS), edits=byte_edits, partial=st.booleans())
def test_version_4_sections_mutated_with_crcs_fixed(tag, edits, partial):
    sections = dict(v4_sections())
    sections[tag] = apply_edits(sections[tag], edits)
    assert_decodes_or_rejects(container.pack(sections, version=4, checkpoints=("BAND",)), partial=partial)


def test_the_fuzzed_version_4_file_is_the_codec_s():
    """The fuzz cases above pack what the codec wrote, with its checkpoints: unedited, the same bytes."""
    assert container.pack(v4_sections(), version=4, checkpoints=("BAND",)) == valid_blob(2)


@settings(FUZZ, max_examples=300)
@given(edits=byte_edits)
def test_version_4_prefixes_mutated(edits):
    """A cut file with damage in what arrived: decoded (the damage missed what is used) or rejected."""
    blob = apply_edits(valid_blob(2), edits)
    assert_decodes_or_rejects(blob, partial=True)


def test_every_prefix_of_a_version_4_file_decodes_once_its_band_table_is_in():
    blob = valid_blob(2)
    at, length, framed = container.layout(blob)["GEOM"]
    geometry_at = at - (framed - length)  # GEOM's tag byte: the checkpoint after BAND is in
    for cut in range(len(blob) + 1):
        outcome = assert_decodes_or_rejects(blob[:cut], partial=True)
        assert outcome == ("decoded" if cut >= geometry_at else "rejected"), cut
