"""The worked example of ``docs/container.md``: a tiny container, every field read back from the spec alone.

The reader here is written from ``docs/container.md`` only (it imports
nothing of spectralc's format code): both framings (versions 1-3, and the
compact one of version 4 with its checkpoints and implied sections), CRCs,
both forms of PARM, the varint tables, SEED, CHCK, the outer layout of CONN,
GEOM and OUTL, and the probe hash of the checksum, and the progressive layout
of version 2 (BAND and the chunked GEOM). ``tests/test_container_doc.py`` checks its results against the
codec's own reader and the doc's example block against this script's output.

    python docs/container_example.py            # print the example block
    python docs/container_example.py --write    # replace it in docs/container.md
"""

from __future__ import annotations

import struct
import sys
import zlib
from pathlib import Path

import numpy as np

DOC = Path(__file__).resolve().parent / "container.md"
BEGIN, END = "<!-- example:begin -->", "<!-- example:end -->"

# The example mesh: a regular octahedron, one patch (P = 6), step 0.05 of the diagonal.
OCTAHEDRON_V = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
OCTAHEDRON_F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
SETTINGS = dict(step=0.05, keep=1.0, patch_size=6, workers=1)


def example_blob():
    """The example container, written by the codec."""
    import spectralc

    return spectralc.encode(OCTAHEDRON_V, OCTAHEDRON_F, **SETTINGS)


# --- a reader written from the spec ---------------------------------------------


class Cursor:
    def __init__(self, data, base=0):
        self.data, self.pos, self.base = data, 0, base
        self.rows = []

    def take(self, n, field, value=None):
        at = self.pos
        raw = self.data[at : at + n]
        if len(raw) != n:
            raise ValueError(f"{field}: truncated")
        self.pos += n
        self.rows.append((self.base + at, raw, field, value))
        return raw

    def unpack(self, fmt, field, show=None):
        values = struct.unpack(fmt, self.take(struct.calcsize(fmt), field))
        value = values[0] if len(values) == 1 else values
        self.rows[-1] = self.rows[-1][:3] + ((show(value) if show else value),)
        return value

    def varint(self, field, show=None):
        value, shift, start = 0, 0, self.pos
        while True:
            byte = self.data[self.pos]
            self.pos += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                break
        self.rows.append((self.base + start, self.data[start : self.pos], field, show(value) if show else value))
        return value


def unzigzag(z):
    return (z >> 1) ^ -(z & 1)


def splitmix64(x):
    """The doc's SplitMix64 finaliser, on Python ints (mod 2^64)."""
    mask = (1 << 64) - 1
    x = (x + 0x9E3779B97F4A7C15) & mask
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & mask
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & mask
    return x ^ (x >> 31)


def probe(n, m, seed):
    """The doc's probe vectors ``R[j, c]`` in [-1, 1)."""
    mask = (1 << 64) - 1
    R = np.empty((n, m))
    for j in range(n):
        for c in range(m):
            key = (j * 0x100000001B3 + c * 0x1000193 + seed * 0x5851F42D4C957F2D) & mask
            R[j, c] = (splitmix64(key) >> 11) * 2.0**-52 - 1.0
    return R


def read(blob):
    """Parse a container as the doc says; returns ``(rows, fields)``.

    ``rows`` are ``(offset, bytes, field, value)`` for the example table;
    ``fields`` the values a decoder needs (PARM, kept counts, seeds, checksum...),
    with ``fields["sections"]`` every section's payload, implied ones included.
    """
    head = Cursor(blob)
    head.take(8, "magic", "\\x89SPC\\r\\n\\x1a\\n")
    assert blob[:8] == b"\x89SPC\r\n\x1a\n"
    if blob[8] == 4:
        return read_compact(blob, head)
    version = head.unpack("<H", "version")
    head.unpack("<H", "flags")
    n_sections = head.unpack("<H", "n_sections")
    head.unpack("<H", "reserved")
    crc = head.unpack("<I", "header CRC32", lambda v: f"0x{v:08X}")
    assert crc == zlib.crc32(blob[:16]) and version in (1, 2, 3)
    rows, fields, pos = head.rows, {"sections": {}, "version": version}, 20
    for _ in range(n_sections):
        frame = Cursor(blob[pos : pos + 12], pos)
        tag = frame.take(4, "section tag").decode("ascii")
        frame.rows[-1] = frame.rows[-1][:3] + (tag,)
        length = frame.unpack("<I", "payload length")
        crc = frame.unpack("<I", "payload CRC32", lambda v: f"0x{v:08X}")
        payload = blob[pos + 12 : pos + 12 + length]
        assert zlib.crc32(payload) == crc
        rows += frame.rows
        rows += read_section(tag, Cursor(payload, pos + 12), fields)
        pos += 12 + length
    assert pos == len(blob)
    return rows, fields


def read_compact(blob, head):
    """Version 4: one-byte tag codes, varint lengths, a CRC32 at each checkpoint over all bytes since the last."""
    version = head.unpack("<B", "version")
    n_sections = head.varint("n_sections")
    rows, fields, pos = head.rows, {"sections": {}, "version": version}, head.pos
    covered_from = 0
    for i in range(n_sections):
        frame = Cursor(blob[pos : pos + 6], pos)
        code = frame.unpack("<B", "section code")
        tag = SECTION_NAMES[code & 0x7F]
        frame.rows[-1] = frame.rows[-1][:3] + (f"{tag}" + (", checkpoint follows" if code & 0x80 else ""),)
        length = frame.varint("payload length")
        rows += frame.rows
        start = pos + frame.pos
        payload = blob[start : start + length]
        assert len(payload) == length
        if i == n_sections - 1:
            assert code & 0x80, "the last section is a checkpoint"
        rows += read_section(tag, Cursor(payload, start), fields)
        pos = start + length
        if code & 0x80:
            crc = Cursor(blob[pos : pos + 4], pos)
            value = crc.unpack("<I", "checkpoint CRC32 (of every byte since the last checkpoint)", lambda v: f"0x{v:08X}")
            assert value == zlib.crc32(blob[covered_from:pos])
            rows += crc.rows
            pos += 4
            covered_from = pos
    assert pos == len(blob)
    fill_implied(fields)
    return rows, fields


def fill_implied(fields):
    """Version 4: the required sections the writer omitted, as the doc's table of implied payloads says."""
    sections, n_patches = fields["sections"], fields["params"]["n_patches"]
    for tag in ("KEEP", "SEED", "BAND", "GEOM", "OUTL"):
        if tag in sections:
            continue
        if "PRED" in sections:  # the geometry is elsewhere: every spectral section is empty
            sections[tag] = b""
        elif tag == "KEEP":
            sections[tag] = bytes(n_patches)
            fields["keep_deltas"] = [0] * n_patches
        elif tag == "SEED":
            sections[tag] = bytes(4)
            fields["seeds"] = []
        elif tag == "OUTL":
            sections[tag] = NO_OUTLIERS
            fields["outliers"] = 0
        else:
            raise AssertionError(f"missing section {tag}")


def read_section(tag, body, fields):
    READERS.get(tag, read_other)(body, fields)
    assert body.pos == len(body.data), tag
    fields["sections"][tag] = body.data
    return body.rows


def read_parm(c, fields):
    if fields["version"] == 4:
        return read_compact_parm(c, fields)
    names = ("n_vertices", "n_faces", "n_patches", "patch_size")
    p = {name: c.unpack("<I", name) for name in names}
    p["laplacian"] = c.unpack("<B", "Laplacian code", lambda v: f"{v} ({LAPLACIAN_NAMES[v]})")
    c.unpack("<B", "flags")
    c.take(2, "padding")
    p["step"] = c.unpack("<d", "step (of the diagonal)", repr)
    p["origin"] = [c.unpack("<d", f"origin {axis}", repr) for axis in "xyz"]
    p["diagonal"] = c.unpack("<d", "diagonal", repr)
    code = c.unpack("<d", "keep code", repr)
    p["keep"] = code if code > 0 else int(-code)
    length = c.unpack("<B", "length L of the METIS version")
    p["metis"] = c.take(length, "pymetis version").decode("ascii")
    c.rows[-1] = c.rows[-1][:3] + (p["metis"],)
    fields["params"] = p


def read_compact_parm(c, fields):
    p = {name: c.varint(name) for name in ("n_vertices", "n_faces", "n_patches", "patch_size")}
    form = c.unpack("<B", "form", lambda v: f"0x{v:02X}")
    assert not form & 0x80
    p["laplacian"] = form & 0x03
    c.rows[-1] = c.rows[-1][:3] + (f"0x{form:02X}: {LAPLACIAN_NAMES[form & 3]}"
                                   + "".join(f", origin {a}" for a, bit in zip("xyz", (4, 8, 16)) if form & bit)
                                   + (", keep" if form & 0x20 else "") + (", METIS" if form & 0x40 else ""),)
    p["step"] = c.unpack("<d", "step (of the diagonal)", repr)
    p["diagonal"] = c.unpack("<d", "diagonal", repr)
    p["origin"] = [c.unpack("<d", f"origin {a}", repr) if form & bit else 0.0 for a, bit in zip("xyz", (4, 8, 16))]
    code = c.unpack("<d", "keep code", repr) if form & 0x20 else 1.0
    p["keep"] = code if code > 0 else int(-code)
    p["metis"] = ""
    if form & 0x40:
        length = c.unpack("<B", "length L of the METIS version")
        p["metis"] = c.take(length, "pymetis version").decode("ascii")
        c.rows[-1] = c.rows[-1][:3] + (p["metis"],)
    fields["params"] = p


def read_conn(c, fields):
    c.take(4, "CONN magic", "SCEB")
    c.unpack("<B", "CONN version")
    flags = c.unpack("<B", "CONN flags (1 = preserve order)")
    conn = {name: c.varint(name) for name in
            ("n_vertices", "n_faces", "n_eb_components", "n_eb_triangles", "n_fallback_components")}
    for name in ("skipped pops", "handle gluings", "dummy vertices", "vertex splits"):
        count = c.varint(f"count of {name}")
        for i in range(count):
            c.varint(f"{name} [{i}]")
    symbols = c.varint("length of the CLERS symbol stream")
    c.take(symbols, "range-coded CLERS symbols (last to first)")
    c.varint("fallback face count")
    fallback = c.varint("length of the lzma fallback faces")
    c.take(fallback, "fallback faces (lzma)")
    if flags & 1:
        c.take(len(c.data) - c.pos, "vertex permutation (lzma)")
    fields["connectivity"] = conn


def read_keep(c, fields):
    n_patches = fields["params"]["n_patches"]
    fields["keep_deltas"] = [unzigzag(c.varint(f"patch {p}: kept − target, zigzag", unzigzag))
                             for p in range(n_patches)]


def read_seed(c, fields):
    count = c.unpack("<I", "seed override count")
    fields["seeds"] = [c.unpack("<IIB", f"override {i}: patch, cluster start, seed") for i in range(count)]


def read_entropy_payload(c, length, prefix=""):
    c.unpack("<B", prefix + "entropy payload tag")
    c.unpack("<I", prefix + "CRC32 of the decoded values", lambda v: f"0x{v:08X}")
    words = (length - 5) // 4
    c.take(4 * words, f"{words} range-coder words (u32)")


def read_geom(c, fields):
    if fields["version"] == 1:
        read_entropy_payload(c, len(c.data))
        return
    for j, length in enumerate(fields["band"]["lengths"]):
        read_entropy_payload(c, length, f"chunk {j}: ")


def read_band(c, fields):
    n_chunks = c.unpack("<B", "chunk count C")
    energy = c.unpack("<f", "error energy with no chunk (f32)", repr)
    lengths = [c.varint(f"chunk {j}: payload length") for j in range(n_chunks)]
    records = [c.unpack("<Bfd", f"chunk {j}: last band rank, energy left, checksum sum",
                        lambda v: f"{v[0]}, {v[1]:.6g}, {v[2]!r}") for j in range(n_chunks)]
    fields["band"] = {"energy": energy, "lengths": lengths, "last_ranks": [r[0] for r in records],
                      "remaining": [r[1] for r in records], "probe_sums": [r[2] for r in records]}


def read_chck(c, fields):
    fields["checksum"] = [c.unpack("<d", f"checksum sum {j}", repr) for j in range(CHECKSUM_PROBES)]


def read_other(c, fields):
    """A section this example does not parse (PRED, DETL, the attributes...): its payload as a whole."""
    c.take(len(c.data), "payload (not parsed by this example)")


def read_outl(c, fields):
    count = c.unpack("<I", "outlier count m")
    gaps = c.unpack("<I", "length of the index-gap payload")
    if gaps:
        c.take(gaps, "entropy payload: index gaps")
    rest = len(c.data) - c.pos
    c.take(rest, "entropy payload: residual levels")
    fields["outliers"] = count


LAPLACIAN_NAMES = {0: "kirchhoff", 1: "tutte"}
SECTION_NAMES = {1: "PARM", 2: "CONN", 3: "KEEP", 4: "SEED", 5: "BAND", 6: "GEOM", 7: "OUTL", 8: "CHCK",
                 9: "PRED", 10: "PNTS", 11: "SOLV", 12: "UVSM", 13: "UVCO", 14: "NRML", 15: "MATL",
                 16: "COLR", 17: "DETL", 18: "CRVH", 19: "CRVG"}
#: OUTL with no correction: count 0, the 5-byte gap payload, the 5-byte level payload (the empty stream).
NO_OUTLIERS = bytes.fromhex("00000000" "05000000" "0169df2265" "0169df2265")
CHECKSUM_PROBES = 2
READERS = {"PARM": read_parm, "CONN": read_conn, "KEEP": read_keep, "SEED": read_seed, "GEOM": read_geom,
           "CHCK": read_chck, "OUTL": read_outl, "BAND": read_band}
N_BANDS = 50  # 2 + B * 24, B = 2 bands per octave


def band_rank(i, n_p, bands_per_octave=2):
    """The doc's band of coefficient ``i`` of a patch of ``n_p`` vertices, as a progressive rank."""
    if i == 0:
        return 0
    band = min(1 + ((n_p**bands_per_octave // i**bands_per_octave).bit_length() - 1), N_BANDS - 1)
    return N_BANDS - band


def target_count(keep, n):
    """The KEEP table's reference: ceil(keep·n) in float64 for a fraction, min(count, n) for a count."""
    return min(int(np.ceil(keep * n)), n) if isinstance(keep, float) else min(keep, n)


def table(blob):
    rows, _ = read(blob)
    lines = ["| offset | bytes | field | value |", "|---|---|---|---|"]
    for offset, raw, field, value in rows:
        if not raw:
            continue
        hexes = raw.hex(" ")
        if len(raw) > 12:
            hexes = raw[:8].hex(" ") + f" … ({len(raw)} bytes)"
        lines.append(f"| {offset} | `{hexes}` | {field} | {'' if value is None else value} |")
    return "\n".join(lines)


def block(blob):
    """The markdown between the doc's example markers."""
    return "\n".join([
        BEGIN,
        "",
        f"`spectralc.encode(octahedron, step=0.05, keep=1.0, patch_size=6)`: {len(blob)} bytes "
        f"(version {blob[8]}).",
        "",
        table(blob),
        "",
        END,
    ])


def main(argv):
    text = block(example_blob())
    if "--write" in argv:
        doc = DOC.read_text()
        start, end = doc.index(BEGIN), doc.index(END) + len(END)
        DOC.write_text(doc[:start] + text + doc[end:])
    else:
        print(text)


if __name__ == "__main__":
    main(sys.argv[1:])
