import json

import numpy as np
import pytest
import torch

from manidp.bench.table1 import table1_for_task
from manidp.data import write_episode
from manidp.data.synthetic_bme import SyntheticBMEConfig, synthesize_bme_demos
from manidp.errors import InvalidInputError
from manidp.eval.profile_metrics import score_profiles
from manidp.learning import SPDGMM
from manidp.manipulability.metrics import mra


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny batched linear algebra: a second torch thread only contends for the shared cores (on a
    loaded 2-core machine the fits ran 30x slower with 2 threads)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


TCI = [0.9, 0.2, 0.8, 0.7, 0.85, 0.75]  # the episode of TCI 0.2 is never chosen


@pytest.fixture(scope="module")
def turning(tmp_path_factory):
    """Six episodes whose stored BMEs are elongated, turning ellipsoids (where flat GMR is poor)."""
    root = tmp_path_factory.mktemp("turning")
    demos = synthesize_bme_demos(SyntheticBMEConfig(scenario="turning", n_demos=6, n_steps=40, seed=3))
    for k, tci in enumerate(TCI):
        extra = {"/observations/bme": demos.X[k], "/observations/tci": np.full(40, tci)}
        write_episode(root / f"episode_{k:04d}.hdf5", np.zeros((40, 14)), extra=extra)
    return root


def test_table1_spd_beats_flat_and_leave_one_out_is_harder(turning):
    res = table1_for_task(turning, "bam", n_components=3, n_demos=5, robot=None)
    assert json.loads(json.dumps(res)) == res  # pure data
    assert res["episodes"] == [f"episode_{k:04d}.hdf5" for k in (0, 2, 3, 4, 5)]
    assert res["select"] == "best-tci:5" and res["demo_condition_number_max"] > 10  # elongated ellipsoids
    spd, flat = res["methods"]["SPD-GMR"], res["methods"]["GMM-GMR"]
    assert spd["in_sample"]["mra_mean"] > flat["in_sample"]["mra_mean"] + 0.02
    assert spd["leave_one_out"]["mra_mean"] >= flat["leave_one_out"]["mra_mean"]
    for m in (spd, flat):
        assert m["leave_one_out"]["mra_mean"] <= m["in_sample"]["mra_mean"]
        assert len(m["in_sample"]["mra_per_demo"]) == 5
        assert m["in_sample"]["mra_std"] == pytest.approx(np.std(m["in_sample"]["mra_per_demo"]))
        assert m["in_sample"]["non_spd_share"] == m["in_sample"]["non_spd_steps"] / 200
    assert spd["in_sample"]["non_spd_steps"] == 0
    # the in-sample SPD-GMR score is the MRA of each demonstration against a refitted profile
    demos = [np.asarray(d["bme"]) for d in res["curves"]["demos"]]
    t = np.asarray(res["curves"]["demos"][0]["t"])
    model = SPDGMM(3).fit(np.concatenate([t] * 5), np.concatenate(demos))
    mean, _ = model.regress(t)
    expected = [float(mra(x, mean)) for x in demos]
    assert spd["in_sample"]["mra_per_demo"] == pytest.approx(expected, abs=1e-6)
    assert len(res["curves"]["centres"]["t"]) == 3
    assert np.asarray(res["curves"]["profiles"]["GMM-GMR"]).shape == (40, 3, 3)


def test_table1_rejects_bad_input(turning):
    with pytest.raises(InvalidInputError, match="kind"):
        table1_for_task(turning, "bme", robot=None)
    with pytest.raises(InvalidInputError, match="n_demos"):
        table1_for_task(turning, "bam", n_demos=1, robot=None)


def test_score_profiles_takes_demonstrations_of_different_lengths():
    demos = synthesize_bme_demos(SyntheticBMEConfig(n_demos=2, n_steps=30, seed=1)).X
    xs = [demos[0], demos[1, :20]]
    score = score_profiles(xs, [x.copy() for x in xs])
    assert score.mra_per_demo == pytest.approx([1.0, 1.0]) and score.n_steps == 50
    flipped = xs[1].copy()
    flipped[3] = -flipped[3]
    assert score_profiles(xs, [xs[0], flipped]).non_spd_steps == 1
