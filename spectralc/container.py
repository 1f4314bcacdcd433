"""Container stage: the versioned ``.spc`` binary format (spec: ``docs/container.md``).

Layout (all integers little-endian)::

    magic        8 bytes   89 53 50 43 0D 0A 1A 0A   ("\\x89SPC\\r\\n\\x1a\\n")
    version      u16       FORMAT_VERSION (or an older one of READABLE_VERSIONS)
    flags        u16       reserved, 0
    n_sections   u16
    reserved     u16       0
    header_crc   u32       CRC32 of the 16 bytes above
    sections     n_sections × { tag: 4 ASCII bytes, length: u32, crc32: u32, payload }

This module knows sections only as tagged byte strings; what is inside each
is the business of the stage that wrote it. :func:`unpack_prefix` reads the
complete sections of a truncated file (progressive decoding).
"""

from __future__ import annotations

import struct
import zlib

from .errors import ContainerError

MAGIC = b"\x89SPC\r\n\x1a\n"
#: Version 2 (band-ordered, progressive geometry) is written by default.
FORMAT_VERSION = 2
#: Versions :func:`unpack` reads; version 1 (one geometry section) stays readable and writable.
#: Version 3 is version 2 with optional sections (``bitstream.OPTIONAL_TAGS``), written only when one is present.
READABLE_VERSIONS = (1, 2, 3)
_HEADER = struct.Struct("<8sHHHH")
_SECTION = struct.Struct("<4sII")
SECTION_HEADER_SIZE = _SECTION.size
MAX_SECTIONS = 64


def pack(sections, version=FORMAT_VERSION) -> bytes:
    """Serialise ``{tag: payload}`` (tags: 4 ASCII characters) into a container of ``version``.

    Examples
    --------
    >>> blob = pack({"TEST": b"hello"})
    >>> unpack(blob)["TEST"]
    b'hello'
    """
    if version not in READABLE_VERSIONS:
        raise ValueError(f"unknown container version {version}")
    head = _HEADER.pack(MAGIC, version, 0, len(sections), 0)
    parts = [head, struct.pack("<I", zlib.crc32(head))]
    for tag, payload in sections.items():
        tag_bytes = tag.encode("ascii")
        if len(tag_bytes) != 4:
            raise ValueError(f"section tag must be 4 ASCII characters: {tag!r}")
        parts.append(_SECTION.pack(tag_bytes, len(payload), zlib.crc32(payload)))
        parts.append(bytes(payload))
    return b"".join(parts)


def version(data):
    """The format version of a container, after checking its magic and header CRC.

    Raises
    ------
    ContainerError
        Wrong magic, truncated or corrupted header, or a version this
        spectralc does not read.
    """
    return _read_header(memoryview(bytes(data[: _HEADER.size + 4])), verify=True)[0]


def _read_header(data, verify):
    """``(version, n_sections)`` of a header, checked."""
    if len(data) == 0:
        raise ContainerError("empty file (not a spectralc file)")
    if bytes(data[:8]) != MAGIC[: len(data)]:
        raise ContainerError("not a spectralc file")
    if len(data) < _HEADER.size + 4:
        raise ContainerError("file is truncated (incomplete header)")
    magic, version, flags, n_sections, _ = _HEADER.unpack_from(data)
    (header_crc,) = struct.unpack_from("<I", data, _HEADER.size)
    if verify and zlib.crc32(data[: _HEADER.size]) != header_crc:
        raise ContainerError("header is corrupted (CRC mismatch)")
    if version not in READABLE_VERSIONS:
        readable = " and ".join(str(v) for v in READABLE_VERSIONS)
        raise ContainerError(f"unsupported container version {version} (this spectralc reads versions {readable})")
    if n_sections > MAX_SECTIONS:
        raise ContainerError(f"header declares {n_sections} sections (corrupted?)")
    return version, n_sections


def unpack(data, verify=True):
    """Parse and verify a container; return ``{tag: payload}`` in file order.

    Raises
    ------
    ContainerError
        Wrong magic, unknown version, truncation, a section running past the
        end, trailing garbage or a CRC mismatch.
    """
    return _sections(memoryview(bytes(data)), verify, partial=False)[0]


def unpack_prefix(data):
    """The complete sections of a possibly truncated container, and the start of the one cut short.

    A complete section must still pass its CRC (corruption is an error,
    truncation is not); the section the end of ``data`` cuts cannot be
    checked here, so its owner must check what it uses of it.

    Returns
    -------
    sections : dict {tag: payload}
        The sections that arrived whole, in file order.
    cut : (str or None, bytes) or None
        None when the file is complete; else the tag of the section cut short
        (None when its header is cut too) and the part of its payload that arrived.

    Raises
    ------
    ContainerError
        As :func:`unpack`, except for truncation after the header.
    """
    return _sections(memoryview(bytes(data)), True, partial=True)


def _sections(data, verify, partial):
    version, n_sections = _read_header(data, verify)
    pos = _HEADER.size + 4
    sections = {}
    for _ in range(n_sections):
        if pos + _SECTION.size > len(data):
            if partial:
                return sections, (None, b"")
            raise ContainerError("file is truncated (section header missing)")
        tag, length, crc = _SECTION.unpack_from(data, pos)
        pos += _SECTION.size
        try:
            name = tag.decode("ascii")
        except UnicodeDecodeError:
            raise ContainerError("corrupted section tag") from None
        if length > len(data) - pos:
            if partial:
                return sections, (name, bytes(data[pos:]))
            raise ContainerError(f"file is truncated (section {name} runs past the end)")
        payload = bytes(data[pos : pos + length])
        pos += length
        if verify and zlib.crc32(payload) != crc:
            raise ContainerError(f"section {name} is corrupted (CRC mismatch)")
        if name in sections:
            raise ContainerError(f"section {name} appears twice")
        sections[name] = payload
    if pos != len(data):
        raise ContainerError(f"{len(data) - pos} unexpected bytes after the last section")
    return sections, None
