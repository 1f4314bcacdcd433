"""Rate control: bounds met with the real metric, sizes met exactly, few measurements."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import spectralc
from spectralc import codec, metrics, rate_control
from spectralc.analysis import analyse, reconstruct
from spectralc.encoder import encode_analysis
from spectralc.cli import main
from spectralc.metrics import surface_error

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


@pytest.fixture(scope="module")
def analysis():
    m = spectralc.read(SAMPLES / "fandisk.obj")
    return analyse(m.vertices, m.faces, keep_bases=True)


@pytest.mark.parametrize("bound", [1e-3, 2e-4])
def test_max_rms_error_is_met_by_the_decoded_file_without_waste(analysis, bound):
    r = rate_control.encode_for_error(analysis, bound)
    V, F = codec.decode(r.blob)
    measured = surface_error(analysis.vertices, analysis.faces, V, F, with_max=False)["rms"]
    assert measured <= bound
    assert measured >= 0.85 * bound  # not a needlessly fine step
    assert len(r.trials) <= rate_control.MAX_MEASUREMENTS
    # The Parseval prediction with the learnt ratio is close to the truth.
    assert abs(r.predicted - measured) / measured < 0.2


def test_hausdorff_bound(analysis):
    r = rate_control.encode_for_error(analysis, 3e-3, kind="hausdorff")
    V, F = codec.decode(r.blob)
    assert surface_error(analysis.vertices, analysis.faces, V, F)["max"] <= 3e-3


def test_target_size_is_met_and_nearly_filled(analysis):
    target = 6000
    r = rate_control.encode_for_size(analysis, target)
    assert len(r.blob) <= target
    # a step 3 % finer no longer fits: the search did not stop early
    assert len(encode_analysis(analysis, 1.0, r.step / 1.03)) > target


def test_impossible_size_is_a_clear_error(analysis):
    with pytest.raises(spectralc.errors.ParameterError, match="smallest file"):
        rate_control.encode_for_size(analysis, 100)


def test_reconstruct_without_kept_bases_matches(analysis):
    m = spectralc.read(SAMPLES / "fandisk.obj")
    lean = analyse(m.vertices, m.faces, keep_bases=False)
    a = reconstruct(analysis, 1.0, 1e-3)
    b = reconstruct(lean, 1.0, 1e-3)
    assert np.abs(a - b).max() < 1e-9 * analysis.diagonal


def test_parseval_error_is_the_decoded_vertex_error(analysis):
    V, _ = codec.decode(encode_analysis(analysis, 0.5, 2e-3, outlier_factor=0))
    vrms = np.sqrt(np.mean(np.sum((V - analysis.vertices) ** 2, axis=1))) / analysis.diagonal
    assert rate_control.ParsevalError(analysis, 0.5)(2e-3) == pytest.approx(vrms, rel=1e-9)


def test_cli_max_error_and_target_bpv(tmp_path):
    out = tmp_path / "f.spc"
    r = CliRunner().invoke(main, ["encode", str(SAMPLES / "fandisk.obj"), "-o", str(out), "--max-error", "5e-4",
                                  "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["error"]["rms_rel"] <= 5e-4 and rep["rate_control"]["trials"]
    r = CliRunner().invoke(main, ["encode", str(SAMPLES / "fandisk.obj"), "-o", str(out), "--force",
                                  "--target-bpv", "6", "--json"])
    rep = json.loads(r.stdout)
    assert rep["bpv"] <= 6 and out.stat().st_size == rep["bytes"]
    r = CliRunner().invoke(main, ["encode", str(SAMPLES / "fandisk.obj"), "-o", str(out), "--force",
                                  "--step", "1e-3", "--max-error", "1e-3"])
    assert r.exit_code == 2 and "only one of" in r.stderr


def test_searching_the_kept_fraction_never_loses_to_keeping_everything(analysis):
    bound = 1e-3
    joint = rate_control.encode_for_error(analysis, bound, layers=False)
    full = rate_control.encode_for_error(analysis, bound, keep=1.0, layers=False)
    assert joint.keep != 1.0  # a truncated spectrum won: the others were searched too
    assert len(joint.blob) <= len(full.blob)
    V, F = codec.decode(joint.blob)
    assert surface_error(analysis.vertices, analysis.faces, V, F, with_max=False)["rms"] <= bound


def test_default_bound_is_verified_by_one_measurement_with_its_confidence(analysis):
    # Plain files: a detail layer's tangential slack is second order for the
    # closed-form estimate, which then needs a second, calibrated measurement.
    r = rate_control.encode_for_error(analysis, codec.DEFAULT_MAX_ERROR, keep=1.0, layers=False)
    assert len(r.trials) == 1  # the estimate found the step; the metric only verified it
    trial = r.trials[0]
    # As few samples as the target standard error needs (fewer than compare's 60,000), and that error.
    assert rate_control.MIN_VERIFY_SAMPLES <= trial["samples"] < rate_control.VERIFY_SAMPLES
    assert trial["relative_se"] == pytest.approx(rate_control.TARGET_RELATIVE_SE, rel=0.01)
    # The closed-form estimate was within a percent of the measurement.
    assert trial["estimate"] == pytest.approx(trial["measured"], rel=0.01)
    # compare's own draw (the decoded file, the input's order) keeps the bound.
    V, F = codec.decode(r.blob)
    m = spectralc.read(SAMPLES / "fandisk.obj")
    compared = surface_error(m.vertices, m.faces, V, F)
    assert compared["rms"] <= codec.DEFAULT_MAX_ERROR
    # The reported figure is compare's metric within the two draws' sampling noise (3 standard errors).
    noise = np.hypot(trial["relative_se"], metrics.rms_relative_se(
        metrics.displacement_error(analysis.vertices, reconstruct(analysis, r.keep, r.step), analysis.faces),
        compared["samples"]))
    assert abs(r.error["rms"] - compared["rms"]) <= 3 * noise * compared["rms"]


def test_reported_max_is_compares_max(tmp_path):
    """Issue 14.7: the rate-controlled encode reported a face-sample-only max (6 % low on fandisk)."""
    src = SAMPLES / "fandisk.obj"
    spc, out = tmp_path / "f.spc", tmp_path / "f.ply"
    r = CliRunner().invoke(main, ["encode", str(src), "-o", str(spc), "--json"])
    assert r.exit_code == 0, r.output
    reported = json.loads(r.stdout)["error"]
    assert CliRunner().invoke(main, ["decode", str(spc), "-o", str(out)]).exit_code == 0
    r = CliRunner().invoke(main, ["compare", str(src), str(out), "--json"])
    compared = json.loads(r.stdout)
    # Vertex, edge and face samples in both directions on each side: the
    # same quantity, up to the edge samples' placement (other vertex order).
    assert reported["max_rel"] == pytest.approx(compared["error"]["max_rel"], rel=0.01)
    # The max on compare's own count; the RMS on the fewer samples its confidence needs.
    assert reported["max_samples"] == compared["error"]["max_samples"] == compared["error"]["samples"] == 60000
    assert reported["samples"] < reported["max_samples"]
    assert reported["rms_rel"] == pytest.approx(compared["error"]["rms_rel"], rel=0.015)


def test_fast_metric_engine_is_used_for_reconstructions_and_agrees(analysis):
    X = reconstruct(analysis, 1.0, 1e-3)
    assert rate_control._engine(analysis, X, metrics.FaceGeometry(analysis.vertices, analysis.faces)) == "exact"
    fast = surface_error(analysis.vertices, analysis.faces, X, analysis.faces, engine="exact")
    ref = surface_error(analysis.vertices, analysis.faces, X, analysis.faces)
    for key in ("rms", "mean", "max"):
        assert fast[key] == pytest.approx(ref[key], rel=1e-5)


def test_the_verification_finds_the_originals_median_edge_once(analysis, monkeypatch):
    """The engine's choice and the measurement's search radius share the reference's median edge."""
    X = reconstruct(analysis, 1.0, 3e-4)
    plain = rate_control._verify(analysis, X, 4000)
    calls = []
    median_edge = metrics._median_edge
    monkeypatch.setattr(metrics, "_median_edge", lambda V, F: calls.append(len(V)) or median_edge(V, F))
    shared = rate_control._verify(analysis, X, 4000, metrics.FaceGeometry(analysis.vertices, analysis.faces))
    assert len(calls) == 2  # the original's once, the reconstruction's once
    figures = ("rms", "max", "search_radius")
    assert {k: shared[k] for k in figures} == {k: plain[k] for k in figures}


def test_no_file_rate_control_keeps_has_a_max_over_ten_times_its_rms_by_compares_count():
    """The 10x rule judged on compare's sample count, not on the fewer samples the verification draws.

    Before, cheburashka at 3e-4 kept a truncated spectrum whose max was 9.98
    times its RMS on the verification's 32,827 samples and 10.4 times on
    compare's 60,000.
    """
    mesh = spectralc.read(SAMPLES / "cheburashka.obj")
    result = codec.encode(mesh.vertices, mesh.faces, codec.Settings(max_error=3e-4))
    V, F = spectralc.decode(result.blob)
    err = surface_error(result.vertices, result.faces, V, F)
    assert err["rms"] <= 3e-4
    assert err["max"] <= rate_control.MAX_TO_RMS * err["rms"]


def test_a_candidate_near_the_max_to_rms_limit_is_judged_on_compares_count(monkeypatch):
    monkeypatch.setattr(rate_control, "MAX_TO_RMS", 7.0)  # spot at 3e-4: a layer at 7.4 x on compare's count
    mesh = spectralc.read(SAMPLES / "spot.obj")
    result = codec.encode(mesh.vertices, mesh.faces, codec.Settings(max_error=3e-4, mode="spectral"))
    V, F = spectralc.decode(result.blob)
    err = surface_error(result.vertices, result.faces, V, F)
    assert err["max"] <= 7.0 * err["rms"]


def test_a_candidate_whose_vertices_break_the_max_to_rms_rule_costs_no_measurement():
    """cheburashka at 3e-4: keep 0.4's vertices alone are over 10x its RMS; it was measured, and set aside."""
    mesh = spectralc.read(SAMPLES / "cheburashka.obj")
    a = analyse(mesh.vertices, mesh.faces, keep_bases=True)
    r = rate_control.encode_for_error(a, 3e-4)
    assert 0.4 not in [t["keep"] for t in r.trials]  # 0.4 is no longer measured
    # No larger than the file chosen when every candidate was measured (plain, keep 1: 7,677 bytes).
    assert len(r.blob) <= 7677
    V, F = spectralc.decode(r.blob)
    err = surface_error(a.vertices, a.faces, V, F)
    assert err["rms"] <= 3e-4 and err["max"] <= rate_control.MAX_TO_RMS * err["rms"]


def test_candidates_set_aside_unmeasured_are_measured_when_nothing_else_qualifies(monkeypatch, analysis):
    monkeypatch.setattr(rate_control, "MAX_TO_RMS", 2.0)  # every candidate's vertices break it
    r = rate_control.encode_for_error(analysis, 3e-4)
    assert r.trials and all(t["set_aside"] for t in r.trials)
    assert r.error["rms"] <= 3e-4  # the smallest spare within the bound


class _FlipsAbove:
    """An estimate whose candidate flips faces at steps above ``limit`` (value inf), else error = 0.9 step."""

    def __init__(self, limit):
        self.limit, self.steps = limit, []

    def value(self, step):
        self.steps.append(step)
        return np.inf if step > self.limit else 0.9 * step


class _LinearProxy:
    floor = 0.0

    def __call__(self, step):
        return step


def test_a_step_set_aside_for_flips_backs_off_rather_than_jumping_to_the_finest_step():
    # Before the fix the proxy, calibrated on an infinite error, sent the search to the finest
    # step (1e-7) and ten estimates ended far below the bound (horse at 1e-3: 0.0143 -> 1e-7).
    estimate = _FlipsAbove(0.006)  # the first step tried, 0.0095 (the bound), flips
    step = rate_control._search_estimate(estimate, _LinearProxy(), 0.0095, "vertex")
    assert estimate.steps[0] > 0.006
    assert 0.005 < step <= 0.006
    assert min(estimate.steps) > 0.004


def test_a_layer_set_aside_unmeasured_lets_the_next_layer_compete(monkeypatch):
    """cheburashka at 1e-4: alpha 4's layer is the smallest file once alpha 8's is set aside.

    Before the fix, a layer set aside on its vertex maximum handed the choice to the next
    smallest file already found (a plain one, 21 % larger), without searching the next layer.
    """
    mesh = spectralc.read(SAMPLES / "cheburashka.obj")
    a = analyse(mesh.vertices, mesh.faces, keep_bases=True)
    real = rate_control._Estimate.vertex_max

    def vertex_max(self, step):  # alpha 8's vertices break the max/RMS rule at every step
        layer = self.candidate[1]
        return np.inf if layer is not None and layer.alpha == 8.0 else real(self, step)

    monkeypatch.setattr(rate_control._Estimate, "vertex_max", vertex_max)
    r = rate_control.encode_for_error(a, 1e-4)
    assert r.layer is not None and r.layer.alpha == 4.0
    assert all(t["layer"] is None or t["layer"]["alpha"] != 8.0 for t in r.trials)  # never measured
    assert r.error["rms"] <= 1e-4 and r.error["max"] <= rate_control.MAX_TO_RMS * r.error["rms"]


def test_a_coarse_base_that_flips_faces_lets_the_same_layer_with_its_base_at_the_step_compete(monkeypatch):
    mesh = spectralc.read(SAMPLES / "spot.obj")
    a = analyse(mesh.vertices, mesh.faces, keep_bases=True)
    real = rate_control._Estimate.value

    def value(self, step):  # the coarse base flips faces at every step
        layer = self.candidate[1]
        return np.inf if layer is not None and layer.base_step > 1 else real(self, step)

    monkeypatch.setattr(rate_control._Estimate, "value", value)
    r = rate_control.encode_for_error(a, 3e-4)
    assert r.layer == rate_control.detail.Layer(0.125, 8.0, 1.0)
    monkeypatch.setattr(rate_control.detail, "CANDIDATES", rate_control.detail.CANDIDATES[1:])
    assert len(r.blob) == len(rate_control.encode_for_error(a, 3e-4).blob)  # as if it were not there


@pytest.fixture(scope="module")
def wavy():
    import meshgen

    return meshgen.wavy_sheet()


def test_the_predictive_floor_is_not_trusted_where_the_grid_error_grows_slower_than_the_step(wavy):
    # A wavy open sheet: a coarser grid moves its vertices mostly within the surface. Before the
    # fix the floor (2,016 bytes) was over the predictive file (1,376), so the default kept a
    # spectral file of 1,671 bytes without searching the predictive mode.
    V, F = wavy
    auto = codec.encode(V, F, codec.Settings())
    predictive = codec.encode(V, F, codec.Settings(mode="predictive"))
    assert len(auto.blob) <= len(predictive.blob)


def test_a_layer_whose_estimate_reads_low_passes_its_miss_to_the_other_layers(wavy):
    # The first-order estimate reads the sheet 2.4 times low at 1e-4; before the fix each layer
    # spent a measurement learning that, and the spectral search failed after six.
    V, F = wavy
    a = analyse(V, F, keep_bases=True)
    r = rate_control.encode_for_error(a, 1e-4)
    assert r.error["rms"] <= 1e-4


def test_auto_falls_back_to_the_predictive_mode_when_the_spectral_search_fails(monkeypatch):
    mesh = spectralc.read(SAMPLES / "fandisk.obj")

    def fails(*args, **kwargs):
        raise spectralc.errors.ParameterError("could not reach a rms error of 0.0001 (best measured 0.0002)")

    monkeypatch.setattr(rate_control, "encode_for_error", fails)
    r = codec.encode(mesh.vertices, mesh.faces, codec.Settings(max_error=1e-4))
    assert r.mode == "predictive" and "spectral" not in r.mode_sizes
    V, F = spectralc.decode(r.blob)
    assert surface_error(mesh.vertices, mesh.faces, V, F)["rms"] <= 1e-4
