"""Comparing two containers that should be the same file, but for floating-point round-off."""

import numpy as np

from spectralc import container, progressive

#: The checksum sums and band energies are sums over the eigenbasis: they carry LAPACK's round-off, which
#: differs between OpenBLAS's kernels (the reference files were written with its SkylakeX kernel; an AMD
#: EPYC machine of this project's kind runs its Haswell kernel, and these floats differ in their last
#: bits, nothing else does), and a basis solved without being formed (a big mesh's, see
#: ``transform.analyse_patch``) rounds them differently too. They are compared to this relative
#: tolerance, every other byte exactly.
ROUND_OFF = 1e-12


def _floats_of(tag, payload):
    if tag == "CHCK":
        return np.frombuffer(payload, dtype="<f8"), b""
    table = progressive.unpack_table(payload, 1 << 30)
    exact = np.concatenate([table.last_ranks, table.lengths]).tobytes()
    return np.concatenate([[table.energy], table.remaining, table.probe_sums]), exact


def assert_same_file(new, old):
    """``new`` is ``old`` byte for byte, but for the round-off in its checksum and band floats."""
    if new == old:
        return
    assert len(new) == len(old) and container.version(new) == container.version(old)
    a, b = container.unpack(new), container.unpack(old)
    assert list(a) == list(b)
    for tag in a:
        if tag in ("CHCK", "BAND") and a[tag] != b[tag]:
            (x, exact_x), (y, exact_y) = _floats_of(tag, a[tag]), _floats_of(tag, b[tag])
            assert exact_x == exact_y and len(a[tag]) == len(b[tag])
            assert np.allclose(x, y, rtol=ROUND_OFF, atol=ROUND_OFF * np.abs(y).max(initial=1.0))
        else:
            assert a[tag] == b[tag], tag
