"""Container stage: the versioned ``.spc`` binary format (spec: ``docs/container.md``).

Two framings share one magic (all integers little-endian)::

    magic        8 bytes   89 53 50 43 0D 0A 1A 0A   ("\\x89SPC\\r\\n\\x1a\\n")

Versions 1-3 (:data:`FRAMED_VERSIONS`), a fixed header and a CRC per section::

    version      u16       1, 2 or 3
    flags        u16       reserved, 0
    n_sections   u16
    reserved     u16       0
    header_crc   u32       CRC32 of the 16 bytes above
    sections     n_sections × { tag: 4 ASCII bytes, length: u32, crc32: u32, payload }

Version 4 (:data:`COMPACT_VERSION`, written by default), the compact framing
of small files: one-byte tags from :data:`SECTION_CODES`, varint lengths, and
a CRC32 only at *checkpoints*, each covering every byte since the previous
one (the first from byte 0, so the header too)::

    version      u8        4
    n_sections   varint    1..MAX_SECTIONS
    sections     n_sections × { code: u8 (bit 7: a checkpoint follows), length: varint, payload,
                                [crc32: u32 if a checkpoint] }

The last section is always a checkpoint; a writer adds one wherever a
prefix of the file must be verifiable on its own (the progressive layout's
end of prefix, :mod:`spectralc.bitstream`).

This module knows sections only as tagged byte strings; what is inside each
is the business of the stage that wrote it. :func:`unpack_prefix` reads the
verified sections of a truncated file (progressive decoding).
"""

from __future__ import annotations

import struct
import zlib

from . import varint
from .errors import ContainerError

MAGIC = b"\x89SPC\r\n\x1a\n"
#: The compact framing (one-byte tags, varint lengths, checkpoint CRCs) of version 4.
COMPACT_VERSION = 4
#: The version written by default: version 4's compact framing since December 2026.
FORMAT_VERSION = COMPACT_VERSION
#: Versions with the fixed 20-byte header and a 12-byte header per section.
#: Version 1 (one geometry section) stays readable and writable; version 2 is
#: the band-ordered (progressive) layout; version 3 is version 2 with optional
#: sections (``bitstream.OPTIONAL_TAGS``). They stay readable and writable.
FRAMED_VERSIONS = (1, 2, 3)
#: Versions :func:`unpack` reads.
READABLE_VERSIONS = (*FRAMED_VERSIONS, COMPACT_VERSION)
_HEADER = struct.Struct("<8sHHHH")
_SECTION = struct.Struct("<4sII")
#: Bytes of a section's framing in versions 1-3 (tag, length, CRC).
SECTION_HEADER_SIZE = _SECTION.size
MAX_SECTIONS = 64
#: Version 4: the one-byte code of every section tag. Explicit: a reordered
#: table must never change the format. A stage adding a section tag adds its code here.
SECTION_CODES = {"PARM": 1, "CONN": 2, "KEEP": 3, "SEED": 4, "BAND": 5, "GEOM": 6, "OUTL": 7, "CHCK": 8,
                 "PRED": 9, "PNTS": 10, "SOLV": 11, "UVSM": 12, "UVCO": 13, "NRML": 14, "MATL": 15,
                 "COLR": 16, "DETL": 17, "CRVH": 18, "CRVG": 19, "DSTP": 20}
SECTION_NAMES = {code: tag for tag, code in SECTION_CODES.items()}
#: Version 4: bit of a code byte saying that a CRC32 checkpoint follows the section's payload.
CHECKPOINT_BIT = 0x80
#: Version 4: a length varint has at most this many bytes (lengths below 2³⁵; a u32 in practice).
MAX_LENGTH_BYTES = 5
_CRC = struct.Struct("<I")


def pack(sections, version=FORMAT_VERSION, checkpoints=()):
    """Serialise ``{tag: payload}`` (tags: 4 ASCII characters) into a container of ``version``.

    Parameters
    ----------
    sections : dict {tag: bytes}
        In file order.
    version : int
        One of :data:`READABLE_VERSIONS`.
    checkpoints : iterable of str
        Version 4: tags after which a CRC32 checkpoint is written (the last
        section always has one). Ignored by versions 1-3, where every section has its CRC.

    Examples
    --------
    >>> blob = pack({"PARM": b"hello"})
    >>> unpack(blob)["PARM"], len(blob)  # 10 of header, 2 of framing, 5 of payload, 4 of CRC
    (b'hello', 21)
    """
    if version not in READABLE_VERSIONS:
        raise ValueError(f"unknown container version {version}")
    if version == COMPACT_VERSION:
        return _pack_compact(sections, set(checkpoints))
    head = _HEADER.pack(MAGIC, version, 0, len(sections), 0)
    parts = [head, struct.pack("<I", zlib.crc32(head))]
    for tag, payload in sections.items():
        tag_bytes = tag.encode("ascii")
        if len(tag_bytes) != 4:
            raise ValueError(f"section tag must be 4 ASCII characters: {tag!r}")
        parts.append(_SECTION.pack(tag_bytes, len(payload), zlib.crc32(payload)))
        parts.append(bytes(payload))
    return b"".join(parts)


def _pack_compact(sections, checkpoints):
    if not 1 <= len(sections) <= MAX_SECTIONS:
        raise ValueError(f"a version-{COMPACT_VERSION} container holds 1 to {MAX_SECTIONS} sections")
    out = bytearray(MAGIC + bytes([COMPACT_VERSION]) + varint.pack([len(sections)]))
    start = 0
    for i, (tag, payload) in enumerate(sections.items()):
        if tag not in SECTION_CODES:
            raise ValueError(f"section tag {tag!r} has no code in container.SECTION_CODES")
        checkpoint = tag in checkpoints or i == len(sections) - 1
        out.append(SECTION_CODES[tag] | (CHECKPOINT_BIT if checkpoint else 0))
        out += varint.pack([len(payload)])
        out += payload
        if checkpoint:
            out += _CRC.pack(zlib.crc32(out[start:]))
            start = len(out)
    return bytes(out)


def version(data):
    """The format version of a container, after checking its magic (and, versions 1-3, its header CRC).

    A version-4 header has no CRC of its own: its first checkpoint covers it.

    Raises
    ------
    ContainerError
        Wrong magic, truncated or corrupted header, or a version this
        spectralc does not read.
    """
    return _read_header(memoryview(bytes(data[: _HEADER.size + 4])), verify=True)[0]


def _read_header(data, verify):
    """``(version, n_sections, position of the first section)`` of a header, checked."""
    if len(data) == 0:
        raise ContainerError("empty file (not a spectralc file)")
    if bytes(data[:8]) != MAGIC[: len(data)]:
        raise ContainerError("not a spectralc file")
    if len(data) < 10:
        raise ContainerError("file is truncated (incomplete header)")
    if data[8] == COMPACT_VERSION:
        n_sections, pos = _read_varint(data, 9, "header")
        if n_sections is None:
            raise ContainerError("file is truncated (incomplete header)")
        if not 1 <= n_sections <= MAX_SECTIONS:
            raise ContainerError(f"header declares {n_sections} sections (corrupted?)")
        return COMPACT_VERSION, n_sections, pos
    if data[8] not in FRAMED_VERSIONS:
        raise ContainerError(_unsupported(data[8]))
    if len(data) < _HEADER.size + 4:
        raise ContainerError("file is truncated (incomplete header)")
    magic, version, flags, n_sections, _ = _HEADER.unpack_from(data)
    (header_crc,) = struct.unpack_from("<I", data, _HEADER.size)
    if verify and zlib.crc32(data[: _HEADER.size]) != header_crc:
        raise ContainerError("header is corrupted (CRC mismatch)")
    if version not in FRAMED_VERSIONS:
        raise ContainerError(_unsupported(version))
    if n_sections > MAX_SECTIONS:
        raise ContainerError(f"header declares {n_sections} sections (corrupted?)")
    return version, n_sections, _HEADER.size + 4


def _unsupported(version):
    readable = ", ".join(str(v) for v in READABLE_VERSIONS[:-1]) + f" and {READABLE_VERSIONS[-1]}"
    return f"unsupported container version {version} (this spectralc reads versions {readable})"


def _read_varint(data, pos, what):
    """``(value, next position)`` of the varint at ``pos``, or ``(None, len(data))`` when ``data`` ends inside it.

    Raises :class:`ContainerError` on a varint longer than :data:`MAX_LENGTH_BYTES`
    or not in its shortest form (a last byte of 0 after others).
    """
    value = 0
    for i in range(MAX_LENGTH_BYTES):
        if pos + i >= len(data):
            return None, len(data)
        byte = data[pos + i]
        value |= (byte & 0x7F) << (7 * i)
        if not byte & 0x80:
            if byte == 0 and i > 0:
                break
            return value, pos + i + 1
    raise ContainerError(f"{what} is not a valid varint (corrupted?)")


def unpack(data, verify=True):
    """Parse and verify a container; return ``{tag: payload}`` in file order.

    Raises
    ------
    ContainerError
        Wrong magic, unknown version or tag, truncation, a section running
        past the end, trailing garbage or a CRC mismatch.
    """
    return _sections(memoryview(bytes(data)), verify, partial=False)[0]


def unpack_prefix(data):
    """The verified sections of a possibly truncated container, and the start of the first unverified one.

    A section is verified by its CRC (versions 1-3) or by a checkpoint after
    it (version 4): corruption is an error, truncation is not. The first
    section the end of ``data`` leaves unverified (cut short, or whole but
    before a checkpoint that did not arrive) cannot be checked here, so its
    owner must check what it uses of it; sections after it are dropped.

    Returns
    -------
    sections : dict {tag: payload}
        The verified sections, in file order.
    cut : (str or None, bytes) or None
        None when the file is complete; else the tag of the first unverified
        section (None when its header is cut too) and the part of its payload that arrived.

    Raises
    ------
    ContainerError
        As :func:`unpack`, except for truncation after the header.
    """
    return _sections(memoryview(bytes(data)), True, partial=True)[:2]


def layout(data):
    """Where each section of a complete, verified container is: ``{tag: (payload offset, payload length, framed bytes)}``.

    ``framed bytes`` counts the section's payload and its own framing (tag and
    length; in versions 1-3 its CRC too). The container's own bytes, its
    header and (version 4) its checkpoint CRCs, are the rest of the file
    (:func:`overhead`).
    """
    return _sections(memoryview(bytes(data)), True, partial=False)[2]


def overhead(data):
    """Bytes of a complete container that no section's framed size (:func:`layout`) counts: header and checkpoints."""
    return len(data) - sum(framed for _, _, framed in layout(data).values())


def listed_tags(data):
    """The tags a possibly truncated container's framing lists, in order, as far as ``data`` goes, unverified.

    For messages about what a prefix lacks; never trust a payload on its strength.
    """
    data = memoryview(bytes(data))
    version, n_sections, pos = _read_header(data, verify=False)
    tags = []
    for _ in range(n_sections):
        if pos >= len(data):
            break
        if version != COMPACT_VERSION:
            if pos + _SECTION.size > len(data):
                break
            tag, length, _ = _SECTION.unpack_from(data, pos)
            tags.append(tag.decode("ascii", "replace"))
            pos += _SECTION.size + length
            continue
        code = data[pos]
        tags.append(SECTION_NAMES.get(code & ~CHECKPOINT_BIT, "?"))
        length, at = _read_varint(data, pos + 1, "section length")
        if length is None:
            break
        pos = at + length + (_CRC.size if code & CHECKPOINT_BIT else 0)
    return tags


def _sections(data, verify, partial):
    version, n_sections, pos = _read_header(data, verify)
    if version == COMPACT_VERSION:
        return _compact_sections(data, n_sections, pos, verify, partial)
    sections, where = {}, {}
    for _ in range(n_sections):
        if pos + _SECTION.size > len(data):
            if partial:
                return sections, (None, b""), where
            raise ContainerError("file is truncated (section header missing)")
        tag, length, crc = _SECTION.unpack_from(data, pos)
        pos += _SECTION.size
        try:
            name = tag.decode("ascii")
        except UnicodeDecodeError:
            raise ContainerError("corrupted section tag") from None
        if length > len(data) - pos:
            if partial:
                return sections, (name, bytes(data[pos:])), where
            raise ContainerError(f"file is truncated (section {name} runs past the end)")
        payload = bytes(data[pos : pos + length])
        if verify and zlib.crc32(payload) != crc:
            raise ContainerError(f"section {name} is corrupted (CRC mismatch)")
        if name in sections:
            raise ContainerError(f"section {name} appears twice")
        sections[name] = payload
        where[name] = (pos, length, length + _SECTION.size)
        pos += length
    if pos != len(data):
        raise ContainerError(f"{len(data) - pos} unexpected bytes after the last section")
    return sections, None, where


def _compact_sections(data, n_sections, pos, verify, partial):
    """Version 4: sections wait in ``pending`` until a checkpoint verifies them.

    What a section's tag says (unknown, or repeated) is judged only once its
    checkpoint is verified, so that a damaged byte is reported as damage.
    """
    sections, where, pending = {}, {}, []
    start = 0  # where the bytes the next checkpoint covers begin
    for i in range(n_sections):
        if pos >= len(data):
            return _cut(data, sections, pending, partial)
        code = data[pos] & ~CHECKPOINT_BIT
        name = SECTION_NAMES.get(code)
        length, at = _read_varint(data, pos + 1, f"length of section {name or code}")
        if length is None:
            pending.append((name, code, len(data), 0))
            return _cut(data, sections, pending, partial)
        pending.append((name, code, at, length))
        checkpoint = bool(data[pos] & CHECKPOINT_BIT)
        if i == n_sections - 1 and not checkpoint:
            raise ContainerError("the last section has no checkpoint (corrupted?)")
        end = at + length + (_CRC.size if checkpoint else 0)
        if end > len(data):
            return _cut(data, sections, pending, partial)
        if checkpoint:
            (crc,) = _CRC.unpack_from(data, at + length)
            if verify and zlib.crc32(data[start : at + length]) != crc:
                if len(pending) == 1 and name is not None:
                    raise ContainerError(f"section {name} is corrupted (CRC mismatch)")
                tags = ", ".join(tag or f"code {c}" for tag, c, _, _ in pending)
                raise ContainerError(f"sections {tags}: one of them or their framing is corrupted (CRC mismatch)")
            for tag, c, p_at, p_len in pending:
                if tag is None:
                    raise ContainerError(f"unknown section code {c} (written by a newer spectralc?)")
                if tag in sections:
                    raise ContainerError(f"section {tag} appears twice")
                sections[tag] = bytes(data[p_at : p_at + p_len])
                where[tag] = (p_at, p_len)
            pending, start = [], end
        pos = end
    if pos != len(data):
        raise ContainerError(f"{len(data) - pos} unexpected bytes after the last section")
    # A section's framed bytes: its code byte, its length varint and its payload
    # (a checkpoint's CRC covers several sections: it counts as the container's own).
    framed = {tag: (at, length, 1 + len(varint.pack([length])) + length) for tag, (at, length) in where.items()}
    return sections, None, framed


def _cut(data, sections, pending, partial):
    """The result of a version-4 file that ends before its next checkpoint."""
    if not partial:
        raise ContainerError(f"file is truncated (section {pending[-1][0] or pending[-1][1]} runs past the end)"
                             if pending else "file is truncated (section header missing)")
    if not pending:
        return sections, (None, b""), {}
    tag, _, at, length = pending[0]
    return sections, (tag, bytes(data[at : at + length])), {}
