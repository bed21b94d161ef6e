import json

import pytest

from manidp.eval import ProfileBenchmarkConfig, run_profile_benchmark
from manidp.eval.profile_metrics import score_reproduction
from manidp.learning import SPDGMM
from tests.conftest import random_spd


def test_benchmark_writes_its_files_and_spd_gmr_wins_on_turning_profiles(tmp_path):
    results = run_profile_benchmark(ProfileBenchmarkConfig(out=tmp_path, plots=True))
    for name in (
        "results.json",
        "results.csv",
        "report.md",
        "turning/demos.npz",
        "turning/spd_gmm.json",
        "turning/eigenvalues.png",
        "turning/ellipsoids.png",
        "gentle/spd_cone.png",
    ):
        assert (tmp_path / name).exists(), name
    assert json.loads((tmp_path / "results.json").read_text())["scenarios"].keys() == {"turning", "gentle"}
    SPDGMM.load(tmp_path / "turning" / "spd_gmm.json")
    turning = results["scenarios"]["turning"]["methods"]
    gentle = results["scenarios"]["gentle"]["methods"]
    # elongated, turning ellipsoids: the Riemannian model is clearly better
    assert turning["SPD-GMR"]["mra_mean"] > turning["GMM-GMR"]["mra_mean"] + 0.05
    assert turning["SPD-GMR"]["non_spd_steps"] == 0
    # gentle ones: at least as good (within 1e-3)
    assert gentle["SPD-GMR"]["mra_mean"] >= gentle["GMM-GMR"]["mra_mean"] - 1e-3
    assert "| turning | SPD-GMR |" in (tmp_path / "report.md").read_text()


@pytest.mark.slow
def test_spd_gmr_wins_over_many_seeds(tmp_path):
    for seed in range(5):
        res = run_profile_benchmark(ProfileBenchmarkConfig(out=tmp_path / str(seed), seed=seed, plots=False))
        turning = res["scenarios"]["turning"]["methods"]
        gentle = res["scenarios"]["gentle"]["methods"]
        assert turning["SPD-GMR"]["mra_mean"] > turning["GMM-GMR"]["mra_mean"] + 0.05
        assert gentle["SPD-GMR"]["mra_mean"] >= gentle["GMM-GMR"]["mra_mean"] - 1e-3


def test_score_counts_and_projects_non_spd_steps():
    demo = random_spd(2, 10, seed=1)
    rep = demo[0].clone()
    rep[4] = -rep[4]
    score = score_reproduction(demo, rep)
    assert score.non_spd_steps == 2 and score.n_steps == 20
    assert score.mra_on_spd_steps > score.mra_mean
