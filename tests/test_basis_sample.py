"""A mesh whose patch bases do not all fit in memory: a spread sample stays, the rest go to a file.

The 1M-vertex benchmark mesh is the real case (bench/RESULTS.md, issue 10); here the memory budget is
shrunk so that cheburashka (6,669 vertices, 12 patches) takes the same path.
"""

from pathlib import Path

import numpy as np
import pytest

import spectralc
from spectralc import analysis, codec, metrics, rate_control, transform

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


@pytest.fixture(scope="module")
def mesh():
    return spectralc.read(SAMPLES / "cheburashka.obj")


@pytest.fixture(scope="module")
def whole(mesh):
    return analysis.analyse(mesh.vertices, mesh.faces)


@pytest.fixture(scope="module")
def sampled(mesh, whole):
    """The analysis with float16 bases for about half the patches in memory, the others in a BasisFile."""
    half = sum(len(idx) ** 2 for idx in whole.members)  # bytes of half the float16 bases
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(analysis, "KEEP_BASES_LIMIT", half)
        mp.setattr(analysis, "SAMPLE_BASES_LIMIT", half)
        return analysis.analyse(mesh.vertices, mesh.faces)


def test_the_sample_is_spread_over_the_patches_and_the_rest_is_in_a_file(whole, sampled):
    in_memory = [isinstance(p.basis, np.ndarray) for p in sampled.patches]
    assert 0 < sum(in_memory) < len(in_memory)
    assert in_memory[:4] != [True] * 4  # every other patch, not the first ones in order
    assert all(isinstance(p.basis, transform.SpilledBasis) for p, kept in zip(sampled.patches, in_memory)
               if not kept)
    sample = analysis.basis_sample(sampled)
    assert sample.diagonal == sampled.diagonal and np.array_equal(sample.origin, sampled.origin)
    assert np.array_equal(sample.vertices, sampled.vertices[sample.order])
    assert analysis.basis_sample(whole) is None


@pytest.mark.parametrize("step", [1e-3, 3e-4])
def test_the_sample_estimate_carries_to_the_whole_mesh(whole, sampled, step):
    """The ratio estimator: the sample's surface error per unit of vertex error, times the whole mesh's (exact)."""
    full = rate_control._Estimate(whole, (1.0, None), "rms")(step)
    part = rate_control._Estimate(sampled, (1.0, None), "rms")
    assert part.sample is not None
    estimate = part(step)
    assert abs(estimate["rms"] / full["rms"] - 1) < 0.03
    assert abs(estimate["vertex_rms"] / full["vertex_rms"] - 1) < 0.03


def test_a_mesh_too_big_for_its_bases_meets_the_bound_with_the_same_file(mesh, whole, sampled):
    bound = 3e-4
    big = rate_control.encode_for_error(sampled, bound, keep=1.0)
    small = rate_control.encode_for_error(whole, bound, keep=1.0)
    V, F = codec.decode(big.blob)
    measured = metrics.surface_error(sampled.vertices, sampled.faces, V, F, with_max=False)["rms"]
    assert measured <= bound
    assert len(big.trials) <= 2
    assert abs(len(big.blob) / len(small.blob) - 1) < 0.03


def test_the_sampled_predictive_floor_is_within_its_margin_of_the_whole_one(sampled):
    rival = rate_control.PredictiveRival(sampled, 3e-4)
    sampled_floor, floor = rival._sampled_floor(), rival.floor
    assert sampled_floor is not None and floor is not None
    # It may read high (the sample's patches are islands), never by the margin that rules the mode out.
    assert floor / rate_control.SAMPLED_FLOOR_MARGIN < sampled_floor < rate_control.SAMPLED_FLOOR_MARGIN * floor
    assert rival._far_larger(floor / (2 * rate_control.SAMPLED_FLOOR_MARGIN))
    assert not rival._far_larger(floor)


def test_pruned_corner_search_finds_the_same_maximum(whole):
    """Corners searched farthest-displaced first stop early, with the maximum of searching them all."""
    X = analysis.reconstruct(whole, 1.0, 2e-3)
    V, F = whole.vertices, whole.faces
    used = metrics.used_vertices(F, len(V))
    corners = X[used]
    faces_ = metrics.face_samples(X, F, 2000)
    bounds = np.linalg.norm(X[used] - V[used], axis=1)
    everything = metrics._exact_direction(V, F, (faces_, corners))
    pruned = metrics._exact_direction(V, F, (faces_, None), [(bounds, lambda i: (corners[i], bounds[i]))])
    assert pruned["max"] == everything["max"] > 0
    assert pruned["rms"] == everything["rms"]
    # A cheap reach (here twice the bound) only decides which corners are formed: the same maximum.
    loose = metrics._exact_direction(V, F, (faces_, None), [(2 * bounds, lambda i: (corners[i], bounds[i]))])
    assert loose["max"] == everything["max"]


def test_patches_solved_on_another_executor_keep_no_file(mesh, whole):
    """A cluster's workers cannot write to this process's file: bases past the budget are solved again instead."""
    from concurrent.futures import ThreadPoolExecutor

    half = sum(len(idx) ** 2 for idx in whole.members)
    with pytest.MonkeyPatch.context() as mp, ThreadPoolExecutor(2) as executor:
        mp.setattr(analysis, "KEEP_BASES_LIMIT", half)
        with transform.patches_on(executor):
            assert not transform.solved_here()
            away = analysis.analyse(mesh.vertices, mesh.faces)
    kinds = {type(p.basis) for p in away.patches}
    assert kinds == {np.ndarray, type(None)}
    assert transform.solved_here()


def test_bases_in_the_file_are_read_here_when_patches_go_to_another_executor(sampled):
    """The file's descriptor means nothing to a cluster's worker: a reconstruction reads those bases itself."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    step = 1e-3
    here = analysis.reconstruct(sampled, 1.0, step, outlier_factor=0)
    sampled.cache.pop("positions", None)
    # Spawned workers inherit no descriptor (a dask worker on another machine has none either).
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as executor, \
            transform.patches_on(executor):
        away = analysis.reconstruct(sampled, 1.0, step, outlier_factor=0)
    sampled.cache.pop("positions", None)
    assert np.array_equal(away, here)
