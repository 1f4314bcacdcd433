"""The attribute coders, by name, in the order their sections are written.

A module of its own so that the stage's interface (:mod:`spectralc.attributes`)
imports one registry rather than every coder.
"""

from __future__ import annotations

from . import color, materials, normals, uv

#: name -> coder (the protocol of :mod:`spectralc.attributes`).
CODERS = {"uv": uv, "normals": normals, "materials": materials, "colors": color}
