"""Tests of the entropy-coding stage (spectralc.entropy)."""

import numpy as np
import pytest
import scipy.stats

from spectralc.entropy import GAUSSIAN, LAPLACE, QUANTIZED_LAPLACE, band_contexts, decode_integers, encode_integers, model_table
from spectralc.errors import ContainerError, ParameterError

INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def round_trip(values, contexts, n_contexts):
    payload = encode_integers(values, contexts, n_contexts)
    decoded = decode_integers(payload, contexts, n_contexts)
    assert decoded.dtype == np.int64
    np.testing.assert_array_equal(decoded, np.asarray(values, dtype=np.int64))
    return payload


def empirical_entropy_bytes(values):
    _, counts = np.unique(values, return_counts=True)
    return -(counts * np.log2(counts / counts.sum())).sum() / 8


@pytest.mark.parametrize("seed", range(3))
def test_round_trip_random_laplace_with_many_contexts(seed):
    rng = np.random.default_rng(seed)
    scales = np.exp(rng.uniform(-4, 12, 40))
    contexts = rng.integers(0, 40, 20000)
    values = np.rint(rng.laplace(0, scales[contexts])).astype(np.int64)
    round_trip(values, contexts, 40)


@pytest.mark.parametrize(
    "values",
    [
        np.zeros(1000, dtype=np.int64),
        np.array([INT64_MIN, INT64_MAX, 0, -1, 1, INT64_MIN + 1, INT64_MAX - 1]),
        np.full(50, INT64_MIN),
        np.full(50, INT64_MAX),
        np.array([12345678901234]),
        np.array([-3]),
        np.r_[np.zeros(999, dtype=np.int64), 2**62],  # one outlier among zeros: escape
        np.arange(-5000, 5000) * 977_000_001,  # huge spread: raw low bits
    ],
    ids=["zeros", "extremes", "all-min", "all-max", "single-huge", "single", "outlier", "huge-spread"],
)
def test_round_trip_edge_cases(values):
    values = np.asarray(values, dtype=np.int64)
    round_trip(values, np.zeros(values.size, dtype=int), 1)
    round_trip(values, np.arange(values.size) % 3, 3)


def test_round_trip_empty_and_empty_contexts():
    assert decode_integers(encode_integers([], [], 5), [], 5).size == 0
    # Contexts 0 and 2..6 are unused: they must cost nothing and not disturb decoding.
    round_trip(np.array([4, -4, 9]), np.array([1, 7, 7]), 8)


def test_round_trip_band_contexts_of_patches():
    rng = np.random.default_rng(7)
    sizes, kept = np.array([300, 1200, 17]), np.array([90, 360, 17])
    contexts, n_contexts = band_contexts(sizes, kept)
    index = np.concatenate([np.arange(k) for k in kept])
    scale = np.where(index == 0, 1e6, 100.0 / np.maximum(index, 1))
    values = np.rint(rng.normal(0, np.repeat(scale, 3))).astype(np.int64)
    round_trip(values, contexts.ravel(), n_contexts)


@pytest.mark.parametrize("scale", [0.4, 1.5, 6.0, 40.0, 900.0])
@pytest.mark.parametrize("dist", ["laplace", "norm"])
def test_payload_close_to_entropy(dist, scale):
    """Between the empirical entropy (no static code beats it) and 1 % above
    the ideal code length under the true distribution."""
    rng = np.random.default_rng(int(scale * 10))
    true = getattr(scipy.stats, dist)(scale=scale)
    values = np.rint(true.rvs(size=50000, random_state=rng)).astype(np.int64)
    payload = round_trip(values, np.zeros(values.size, dtype=int), 1)
    ideal = -np.log2(true.cdf(values + 0.5) - true.cdf(values - 0.5)).sum() / 8
    assert empirical_entropy_bytes(values) <= len(payload) <= 1.01 * ideal + 16


def test_band_contexts_are_the_exact_log2_bins():
    sizes, kept = np.array([1000, 64]), np.array([300, 64])
    contexts, n_contexts = band_contexts(sizes, kept, n_axes=3, bands_per_octave=2)
    assert contexts.shape == (364, 3)
    n_bands = n_contexts // 3
    np.testing.assert_array_equal(contexts[:, 1] - contexts[:, 0], n_bands)
    band = contexts[:, 0]
    n = np.repeat(sizes, kept)
    i = np.concatenate([np.arange(k) for k in kept])
    assert np.all(band[i == 0] == 0)
    # floor(2 log2(n/i)) = m  <=>  2^m <= (n/i)^2 < 2^(m+1)
    m = band[i > 0] - 1
    ratio2 = (n[i > 0] / i[i > 0]) ** 2
    assert np.all(2.0**m <= ratio2) and np.all(ratio2 < 2.0 ** (m + 1))
    # Exact at a power of two, where a float log2 of a ratio could round either way.
    assert band_contexts([64], [33], n_axes=1)[0][32, 0] == 1 + 2


def test_band_contexts_rejects_bad_input():
    with pytest.raises(ParameterError):
        band_contexts([10], [11])
    with pytest.raises(ParameterError):
        band_contexts([10, 20], [5])


def test_model_tables_are_monotone_and_symmetric():
    for family, n_codes in ((GAUSSIAN, 256), (LAPLACE, 144), (QUANTIZED_LAPLACE, 144)):
        previous = 0.0
        for code in range(n_codes):
            w, R = model_table(family, code)
            assert w.size == 2 * R + 3
            np.testing.assert_array_equal(w, w[::-1])
            core = w[1:-1]
            assert np.all(np.diff(core[R:]) <= 0)  # decreasing away from 0
            assert w[R + 2] > previous  # ρ grows with the code
            previous = w[R + 2]
    with pytest.raises(ParameterError):
        model_table(LAPLACE, 144)


def _payload():
    rng = np.random.default_rng(3)
    contexts = rng.integers(0, 6, 5000)
    values = np.rint(rng.laplace(0, 3.0 * (contexts + 1))).astype(np.int64)
    return values, contexts, encode_integers(values, contexts, 6)


def test_truncated_payload_raises_container_error():
    values, contexts, payload = _payload()
    for cut in (0, 1, 4, 12, len(payload) // 2, len(payload) - 4, len(payload) - 1):
        with pytest.raises(ContainerError):
            decode_integers(payload[:cut], contexts, 6)


def test_corrupted_payload_raises_container_error_or_decodes_exactly():
    values, contexts, payload = _payload()
    rng = np.random.default_rng(0)
    n_detected = 0
    for position in rng.choice(len(payload), 200, replace=False):
        corrupted = bytearray(payload)
        corrupted[position] ^= 1 << int(rng.integers(8))
        try:
            decoded = decode_integers(bytes(corrupted), contexts, 6)
        except ContainerError:
            n_detected += 1
        else:  # a flip in the coder's final padding bits changes nothing
            np.testing.assert_array_equal(decoded, values)
    assert n_detected >= 190
    with pytest.raises(ContainerError):
        decode_integers(b"\x02" + payload[1:], contexts, 6)  # unknown coder version
    with pytest.raises(ContainerError):
        decode_integers(payload + b"\0\0\0\1", contexts, 6)  # trailing data


def test_garbage_payload_never_hangs_or_crashes():
    contexts = np.arange(100_000) % 4
    rng = np.random.default_rng(5)
    for _ in range(20):
        garbage = rng.integers(0, 256, int(rng.integers(5, 400)), dtype=np.uint8).tobytes()
        with pytest.raises(ContainerError):
            decode_integers(b"\x01" + garbage, contexts, 4)


def test_bad_arguments_raise_parameter_error():
    with pytest.raises(ParameterError):
        encode_integers([1.5, 2.0], [0, 0], 1)
    with pytest.raises(ParameterError):
        encode_integers([1, 2], [0, 1], 1)
    with pytest.raises(ParameterError):
        encode_integers([1, 2], [0], 1)


def test_sparse_contexts_share_a_model_instead_of_paying_for_their_own():
    rng = np.random.default_rng(9)
    values = np.rint(rng.normal(0, 20.0, 400)).astype(np.int64)
    one = encode_integers(values, np.zeros(values.size, dtype=int), 1)
    many = round_trip(values, np.arange(values.size) // 5, 80)  # 80 contexts of 5 values
    # ~2.4 bits of "same model" flag per context; own models would cost ~80 × 20 bits.
    assert len(many) <= len(one) + 40
