"""Container stage: the versioned ``.spc`` binary format (spec: ``docs/container.md``).

Layout (all integers little-endian)::

    magic        8 bytes   89 53 50 43 0D 0A 1A 0A   ("\\x89SPC\\r\\n\\x1a\\n")
    version      u16       FORMAT_VERSION
    flags        u16       reserved, 0
    n_sections   u16
    reserved     u16       0
    header_crc   u32       CRC32 of the 16 bytes above
    sections     n_sections × { tag: 4 ASCII bytes, length: u32, crc32: u32, payload }

This module knows sections only as tagged byte strings; what is inside each
is the business of the stage that wrote it.
"""

from __future__ import annotations

import struct
import zlib

from .errors import ContainerError

MAGIC = b"\x89SPC\r\n\x1a\n"
FORMAT_VERSION = 1
_HEADER = struct.Struct("<8sHHHH")
_SECTION = struct.Struct("<4sII")
SECTION_HEADER_SIZE = _SECTION.size
MAX_SECTIONS = 64


def pack(sections) -> bytes:
    """Serialise ``{tag: payload}`` (tags: 4 ASCII characters) into a container.

    Examples
    --------
    >>> blob = pack({"TEST": b"hello"})
    >>> unpack(blob)["TEST"]
    b'hello'
    """
    head = _HEADER.pack(MAGIC, FORMAT_VERSION, 0, len(sections), 0)
    parts = [head, struct.pack("<I", zlib.crc32(head))]
    for tag, payload in sections.items():
        tag_bytes = tag.encode("ascii")
        if len(tag_bytes) != 4:
            raise ValueError(f"section tag must be 4 ASCII characters: {tag!r}")
        parts.append(_SECTION.pack(tag_bytes, len(payload), zlib.crc32(payload)))
        parts.append(bytes(payload))
    return b"".join(parts)


def unpack(data, verify=True):
    """Parse and verify a container; return ``{tag: payload}`` in file order.

    Raises
    ------
    ContainerError
        Wrong magic, unknown version, truncation, a section running past the
        end, trailing garbage or a CRC mismatch.
    """
    data = memoryview(bytes(data))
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
    if version != FORMAT_VERSION:
        raise ContainerError(
            f"unsupported container version {version} (this spectralc reads version {FORMAT_VERSION})"
        )
    if n_sections > MAX_SECTIONS:
        raise ContainerError(f"header declares {n_sections} sections (corrupted?)")
    pos = _HEADER.size + 4
    sections = {}
    for _ in range(n_sections):
        if pos + _SECTION.size > len(data):
            raise ContainerError("file is truncated (section header missing)")
        tag, length, crc = _SECTION.unpack_from(data, pos)
        pos += _SECTION.size
        try:
            name = tag.decode("ascii")
        except UnicodeDecodeError:
            raise ContainerError("corrupted section tag") from None
        if length > len(data) - pos:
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
    return sections
