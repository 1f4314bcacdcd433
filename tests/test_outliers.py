"""The outlier stage: selection, coding, and its effect on the maximum error."""

from pathlib import Path

import numpy as np
import pytest

import spectralc
from spectralc import codec, container, outliers
from spectralc.analysis import analyse
from spectralc.encoder import encode_analysis
from spectralc.errors import ContainerError
from spectralc.metrics import surface_error

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


def test_select_takes_only_large_displacements_and_respects_the_cap():
    d = np.r_[np.ones(990), np.linspace(5, 10, 10)]
    assert outliers.select(d, factor=2.5).tolist() == list(range(990, 1000))
    capped = outliers.select(d, factor=2.5, max_fraction=0.005)
    assert capped.tolist() == [995, 996, 997, 998, 999]  # the five largest
    assert outliers.select(d, factor=0).size == 0


def test_pack_unpack_round_trip():
    rng = np.random.default_rng(3)
    idx = np.sort(rng.choice(100000, 300, replace=False))
    levels = rng.integers(-40, 40, (300, 3))
    got_idx, got_levels = outliers.unpack(outliers.pack(idx, levels), 100000)
    assert np.array_equal(got_idx, idx) and np.array_equal(got_levels, levels)
    empty = outliers.unpack(outliers.pack(np.zeros(0, int), np.zeros((0, 3), int)), 10)
    assert empty[0].size == 0 and empty[1].shape == (0, 3)


def test_unpack_rejects_indices_past_the_mesh():
    payload = outliers.pack(np.array([5, 99]), np.ones((2, 3), int))
    with pytest.raises(ContainerError):
        outliers.unpack(payload, 50)


def test_corrections_cut_the_maximum_error_for_few_bits():
    m = spectralc.read(SAMPLES / "fandisk.obj")
    a = analyse(m.vertices, m.faces)
    step = 2e-3
    plain = encode_analysis(a, 1.0, step, outlier_factor=0)
    fixed = encode_analysis(a, 1.0, step)
    err_plain = surface_error(a.vertices, a.faces, *codec.decode(plain))
    err_fixed = surface_error(a.vertices, a.faces, *codec.decode(fixed))
    assert err_fixed["max"] < 0.85 * err_plain["max"]
    assert err_fixed["rms"] <= err_plain["rms"]
    assert len(fixed) < 1.05 * len(plain)
    assert len(container.unpack(fixed)["OUTL"]) > 20  # something was corrected
