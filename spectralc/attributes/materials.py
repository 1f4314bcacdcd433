"""Materials and material groups (OBJ ``mtllib``/``usemtl``): section ``MATL``.

The material library file names and the material names are stored as
text; every decoded triangle's material (-1: none, the faces before the
first ``usemtl``) is coded as the change from the previous triangle's,
modulo the number of choices, so a run of one material costs almost
nothing (:func:`spectralc.entropy.encode_integers`, one context).

Payload layout::

    n_libraries (u32 LE), each: length (u16 LE) + UTF-8 name
    n_materials (u32 LE), each: length (u16 LE) + UTF-8 name
    face materials (entropy payload; only when n_materials > 0)
"""

from __future__ import annotations

import struct

import numpy as np

from .. import entropy
from ..errors import ContainerError, ParameterError

TAGS = ("MATL",)
_COUNT = struct.Struct("<I")
_LENGTH = struct.Struct("<H")


def carries(source, settings):
    """``["materials"]`` when ``source`` names a material library or assigns materials."""
    return ["materials"] if _has_materials(source) else []


def _has_materials(source):
    return bool(getattr(source, "mtllib", None)) or getattr(source, "face_materials", None) is not None


def encode(source, context):
    """``{"MATL": ...}`` for ``source``'s libraries and per-face materials (empty when it has none)."""
    if not _has_materials(source):
        return {}
    names = list(source.material_names or [])
    payload = _pack_strings(source.mtllib or []) + _pack_strings(names)
    if names:
        per_face = np.asarray(source.face_materials, dtype=np.int64)[context.corners[:, 0] // 3]
        choices = len(names) + 1
        ids = np.where(per_face < 0, len(names), per_face)
        changes = np.diff(ids, prepend=len(names)) % choices
        payload += entropy.encode_integers(changes, np.zeros(len(changes), np.int64), 1)
    return {"MATL": payload}


def decode(sections, context):
    """``{"mtllib", "material_names", "face_materials"}`` of the decoded mesh."""
    data = sections["MATL"]
    libraries, pos = _unpack_strings(data, 0)
    names, pos = _unpack_strings(data, pos)
    fields = {"mtllib": libraries, "material_names": names, "face_materials": None}
    if names:
        m = len(context.faces)
        changes = entropy.decode_integers(data[pos:], np.zeros(m, np.int64), 1)
        choices = len(names) + 1
        if changes.size and (changes.min() < 0 or changes.max() >= choices):
            raise ContainerError("material section is corrupted")
        ids = (len(names) + np.cumsum(changes)) % choices
        fields["face_materials"] = np.where(ids == len(names), -1, ids)
    elif pos != len(data):
        raise ContainerError("material section has unexpected bytes")
    return fields


def _pack_strings(strings):
    out = [_COUNT.pack(len(strings))]
    for s in strings:
        raw = s.encode("utf-8")
        if len(raw) > 0xFFFF:
            raise ParameterError(f"material name too long ({len(raw)} bytes)")
        out += [_LENGTH.pack(len(raw)), raw]
    return b"".join(out)


def _unpack_strings(data, pos):
    if pos + _COUNT.size > len(data):
        raise ContainerError("material section is truncated")
    (count,) = _COUNT.unpack_from(data, pos)
    pos += _COUNT.size
    if count > len(data):
        raise ContainerError("material section is corrupted")
    strings = []
    for _ in range(count):
        if pos + _LENGTH.size > len(data):
            raise ContainerError("material section is truncated")
        (n,) = _LENGTH.unpack_from(data, pos)
        pos += _LENGTH.size
        if pos + n > len(data):
            raise ContainerError("material section is truncated")
        try:
            strings.append(data[pos : pos + n].decode("utf-8"))
        except UnicodeDecodeError:
            raise ContainerError("material section is corrupted (not UTF-8)") from None
        pos += n
    return strings, pos
