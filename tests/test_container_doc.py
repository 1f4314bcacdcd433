"""docs/container.md against the code: its constants, its probe hash, its section layouts and its worked example.

``docs/container_example.py`` is a reader written from the page alone; here
it reads the example and the reference files, and what it finds must be what
the codec's own reader finds.
"""

import ast
import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

import spectralc
from spectralc import bitstream, container, eigenbasis

ROOT = Path(__file__).resolve().parent.parent
DOC = (ROOT / "docs" / "container.md").read_text()
REFERENCE = sorted((ROOT / "tests" / "reference_files").glob("**/*.spc"))

_spec = importlib.util.spec_from_file_location("container_example", ROOT / "docs" / "container_example.py")
example = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(example)

CONSTANT_ROWS = re.findall(r"^\| `([a-z_]+)\.([A-Za-z_.]+)` \| `(.+)` \|$", DOC, flags=re.M)


def test_the_constants_table_is_there():
    assert len(CONSTANT_ROWS) >= 20


@pytest.mark.parametrize("module, name, text", CONSTANT_ROWS, ids=[f"{m}.{n}" for m, n, _ in CONSTANT_ROWS])
def test_every_documented_constant_is_the_code_s(module, name, text):
    value = importlib.import_module(f"spectralc.{module}")
    for part in name.split("."):
        value = getattr(value, part)
    assert value == ast.literal_eval(text)


#: The example's rows that carry LAPACK's round-off (sums over the eigenbasis, which differ in their last
#: bits between OpenBLAS kernels) and the CRC over them: there the numbers agree to this relative tolerance.
ROUND_OFF_FIELDS = ("energy left, checksum sum", "checkpoint CRC32")
ROUND_OFF = 1e-12


def test_the_worked_example_is_what_the_codec_writes_today():
    blob = example.example_blob()
    start, end = DOC.index(example.BEGIN), DOC.index(example.END) + len(example.END)
    documented, written = DOC[start:end].splitlines(), example.block(blob).splitlines()
    assert len(documented) == len(written)
    for doc_row, row in zip(documented, written):
        if doc_row == row:
            continue
        doc_cells, cells = doc_row.split(" | "), row.split(" | ")
        assert doc_cells[0] == cells[0] and doc_cells[2] == cells[2] and any(f in cells[2] for f in ROUND_OFF_FIELDS)
        if "CRC32" not in cells[2]:
            numbers = [[float(x) for x in c.strip(" |").split(", ")] for c in (doc_cells[3], cells[3])]
            assert np.allclose(*numbers, rtol=ROUND_OFF, atol=0)


def test_the_documented_probe_hash_is_the_code_s():
    for n, m, seed in ((7, 6, bitstream.CHECKSUM_SEED), (5, 3, 0), (4, 2, 15)):
        assert np.array_equal(example.probe(n, m, seed), eigenbasis.probe_vectors(n, m, seed))


@pytest.mark.parametrize("path", REFERENCE, ids=[f"{p.parent.name}-{p.stem}" for p in REFERENCE])
def test_a_reader_written_from_the_doc_reads_what_the_codec_reads(path):
    blob = path.read_bytes()
    _, fields = example.read(blob)
    params = bitstream.params_of(blob)
    assert fields["version"] == container.version(blob)
    assert fields["sections"] == bitstream.read_sections(blob)[1]  # the implied sections of version 4 included
    doc = fields["params"]
    assert (doc["n_vertices"], doc["n_faces"], doc["n_patches"], doc["patch_size"]) == (
        params.n_vertices, params.n_faces, params.n_patches, params.patch_size)
    assert example.LAPLACIAN_NAMES[doc["laplacian"]] == params.laplacian
    assert (doc["step"], doc["diagonal"], doc["keep"], doc["metis"]) == (
        params.quantizer.step, params.quantizer.diagonal, params.keep, params.metis)
    assert fields["seeds"] == [(p, a, s) for p, d in enumerate(bitstream.unpack_seeds(
        fields["sections"]["SEED"], params.n_patches)) for a, s in sorted(d.items())]
    assert len(fields["keep_deltas"]) == params.n_patches


def test_the_documented_kept_count_and_checksum_rules_hold_on_the_example():
    blob = example.example_blob()
    _, fields = example.read(blob)
    p = fields["params"]
    # One patch of all 6 vertices: kept = target + delta.
    counts = bitstream.unpack_keep(fields["sections"]["KEEP"], [p["n_vertices"]], p["keep"])
    assert counts.tolist() == [example.target_count(p["keep"], p["n_vertices"]) + fields["keep_deltas"][0]]
    assert fields["outliers"] == 0
    V, _ = spectralc.decode(blob)
    X = V - np.array(p["origin"])
    R = example.probe(len(X), 3 * example.CHECKSUM_PROBES, 0x5EC7).reshape(len(X), example.CHECKSUM_PROBES, 3)
    sums = np.einsum("nja,na->j", R, X)
    tol = 1e-10 * p["diagonal"] * np.sqrt(3 * len(X) + 1)
    # The example has the progressive layout: BAND's last sum is the first CHCK sum of version 1.
    assert abs(sums[0] - fields["band"]["probe_sums"][-1]) <= tol
    _, fields_v1 = example.read(spectralc.encode(example.OCTAHEDRON_V, example.OCTAHEDRON_F, **example.SETTINGS,
                                                 progressive=False))
    assert np.all(np.abs(sums - np.array(fields_v1["checksum"])) <= tol)


def test_the_documented_kept_count_rule_is_the_code_s():
    for keep in (0.07, 0.3, 1.0, 2, 600, 1000):
        for n in (1, 7, 10, 100, 599, 600):
            assert example.target_count(eigenbasis.parse_count(keep), n) == eigenbasis.resolve_count(keep, n)


@pytest.mark.parametrize("path", [p for p in REFERENCE if p.parent.name in ("v2", "v4")],
                         ids=lambda p: f"{p.parent.name}-{p.stem}")
def test_the_doc_s_band_table_and_band_order_are_the_code_s(path):
    """Version 2: the doc reader's BAND fields, chunk lengths and rank rule against progressive.py."""
    from spectralc import entropy, progressive

    blob = path.read_bytes()
    _, fields = example.read(blob)
    band = fields["band"]
    table = progressive.unpack_table(fields["sections"]["BAND"], example.N_BANDS - 1)
    assert band["lengths"] == table.lengths.tolist() and band["last_ranks"] == table.last_ranks.tolist()
    assert band["probe_sums"] == table.probe_sums.tolist()
    assert sum(band["lengths"]) == len(fields["sections"]["GEOM"])
    assert len(band["lengths"]) >= 1
    for n_p in (2, 6, 299, 600, 601):
        contexts, n_contexts = entropy.band_contexts([n_p], [n_p])
        ranks = progressive.band_ranks(contexts, n_contexts)
        assert [example.band_rank(i, n_p) for i in range(n_p)] == ranks.tolist()


@pytest.mark.parametrize("folder", ["v2", "v4"])
def test_the_documented_error_prediction_holds_on_a_reference_file(folder):
    """sqrt(E_j / n) / d of the doc's BAND table is what decode(partial=True) reports."""
    blob = (ROOT / "tests" / "reference_files" / folder / "suzanne_step1e-3.spc").read_bytes()
    _, fields = example.read(blob)
    p, band = fields["params"], fields["band"]
    report = {}
    spectralc.decode(blob, partial=True, report=report)
    assert report["predicted_rms"] == pytest.approx(np.sqrt(band["remaining"][-1] / p["n_vertices"]) / p["diagonal"])
    report = {}
    # Cut where GEOM's framing starts (version 2's tag, version 4's code byte): no chunk arrived.
    at, length, framed = container.layout(blob)["GEOM"]
    spectralc.decode(blob[: at - (framed - length)], partial=True, report=report)
    assert report["predicted_rms"] == pytest.approx(np.sqrt(band["energy"] / p["n_vertices"]) / p["diagonal"])
