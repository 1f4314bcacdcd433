"""What ``--preserve-order`` keeps of the triangles, and what keeping their order too would cost.

For each mesh: encode with ``--preserve-order`` (fine step), decode, and
compare the triangles with the input's: the same oriented triangles? in the
same order? starting at the same corner? Then the size of the face
permutation and of the first-corner rotations, coded the way the vertex
permutation is (zigzag deltas, byte planes, lzma), in bits per vertex:
an estimate of what storing the triangle order would add. Writes
``bench/results/triangle_order.md``.

    python bench/bench_triangle_order.py
"""

from __future__ import annotations

import lzma
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
import spectralc  # noqa: E402
from spectralc import varint  # noqa: E402

MESHES = [ROOT / "sample_meshes" / n for n in ("suzanne.obj", "spot.obj", "fandisk.obj")]
SHARED = Path("/work/shared/meshes")


def lzma_bytes(values):
    """Bytes of zigzag int32 values, byte planes split, lzma (the vertex permutation's coding)."""
    z = varint.zigzag(np.asarray(values, dtype=np.int64)).astype("<u4")
    planes = z.view(np.uint8).reshape(-1, 4).T.copy()
    return len(lzma.compress(planes.tobytes(), preset=9 | lzma.PRESET_EXTREME))


def rotated_to_min(F):
    """Each triangle rotated so that its smallest index comes first (orientation kept), and the rotation."""
    shift = np.argmin(F, axis=1)
    idx = (np.arange(3)[None, :] + shift[:, None]) % 3
    return np.take_along_axis(F, idx, axis=1), shift


def main():
    rows = []
    paths = MESHES + [p for p in (SHARED / "stanford-bunny.obj", SHARED / "horse.ply") if p.exists()]
    for path in paths:
        m = spectralc.read(path)
        t = time.perf_counter()
        plain = spectralc.encode(m.vertices, m.faces, step=1e-4, keep=1.0)
        kept = spectralc.encode(m.vertices, m.faces, step=1e-4, keep=1.0, preserve_order=True)
        V, F = spectralc.decode(kept)
        a, _ = rotated_to_min(m.faces)
        b, shift_b = rotated_to_min(F)
        _, shift_a = rotated_to_min(m.faces)
        key = lambda R: R[:, 0] * (len(V) ** 2) + R[:, 1] * len(V) + R[:, 2]  # noqa: E731
        ka, kb = key(a), key(b)
        same_set = np.array_equal(np.sort(ka), np.sort(kb))
        order_a = np.argsort(ka, kind="stable")
        perm = order_a[np.searchsorted(ka[order_a], kb)]  # input index of each decoded triangle
        same_order = float(np.mean(perm == np.arange(len(perm))))
        same_corner = float(np.mean(np.all(F == m.faces[perm], axis=1)))
        n = len(m.vertices)
        perm_bits = 8 * lzma_bytes(np.diff(perm, prepend=0)) / n
        rot = (shift_a[perm] - shift_b) % 3  # how far each decoded triangle is turned from the input's
        rot_bits = 8 * lzma_bytes(rot) / n
        rows.append((path.name, n, len(F), same_set, same_order, same_corner,
                     8 * (len(kept) - len(plain)) / n, perm_bits, rot_bits, time.perf_counter() - t))
    lines = ["# Triangle order under --preserve-order", "",
             f"`python bench/bench_triangle_order.py`, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. "
             "Step 1e-4, keep all. 'same triangles' compares oriented triangles as sets; 'in input order' and "
             "'same first corner' are fractions of the decoded triangles. The last two columns estimate what "
             "storing the triangle order (a face permutation) and each triangle's first corner would add, coded "
             "like the vertex permutation.", "",
             "| mesh | V | F | same triangles, same orientation | in input order | same first corner | "
             "vertex order costs (bpv) | + triangle order (bpv, est.) | + first corners (bpv, est.) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, n, m, same_set, order, corner, vbits, pbits, rbits, _ in rows:
        lines.append(f"| {name} | {n} | {m} | {same_set} | {order:.3f} | {corner:.3f} | {vbits:.2f} | "
                     f"{pbits:.2f} | {rbits:.2f} |")
    text = "\n".join(lines) + "\n"
    (ROOT / "bench" / "results" / "triangle_order.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
