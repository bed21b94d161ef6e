import json

import numpy as np
import pytest
import torch

from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.errors import FileFormatError, InvalidInputError, ShapeError
from manidp.learning import VectorGMM, select_by_bic
from manidp.policies import load_policy
from manidp.policies.gmr import GMRConfig, GMRPolicy, fit_gmr_policy
from manidp.robot import DualArm
from manidp.robot.ik import rotation_error

OBJECT_START = np.array([0.0, 0.5, 0.2])


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """EM here runs many tiny tensor ops, which a second thread only slows down on a busy machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    """Six 30-step bimanual episodes around the ALOHA home posture, with an object state."""
    root = tmp_path_factory.mktemp("gmr_eps")
    home = DualArm.aloha().home.numpy()
    gen = np.random.default_rng(0)
    for k in range(6):
        q = synthetic_joint_trajectory(home, steps=30, seed=0) + 0.01 * gen.standard_normal((30, 14))
        obj = np.tile(np.r_[OBJECT_START + 0.01 * gen.standard_normal(3), 1.0, 0, 0, 0], (30, 1))
        write_episode(root / f"episode_{k:04d}.hdf5", q, extra={"/observations/object_state": obj})
    return root


def _obs(object_position=OBJECT_START):
    return {"qpos": np.zeros(14), "object_state": np.r_[object_position, 1.0, 0, 0, 0]}


def test_gmr_reproduces_a_noisy_sine():
    """20 noisy demonstrations of sin(t) over one period, K = 5: the GMR mean follows sin(t)."""
    gen = np.random.default_rng(1)
    steps = np.arange(64)
    demos = [(np.sin(steps / 10.0) + 0.05 * gen.standard_normal(64))[:, None] for _ in range(20)]
    policy = fit_gmr_policy(demos, 5, action_dim=1, gripper_indices=(), horizon=64)
    played = np.array([policy.select_action()[0] for _ in steps])
    error = np.abs(played - np.sin(steps / 10.0))
    assert error.max() < 0.1 and error.mean() < 0.04  # 5 local linear pieces for one period
    line = fit_gmr_policy(demos, 1, action_dim=1, gripper_indices=())  # one line cannot follow it
    assert np.abs(line.actions(steps)[:, 0] - np.sin(steps / 10.0)).max() > 0.5
    chunk = policy.predict_action_chunk(episode_step=0)
    assert chunk.shape == (1, 64, 1)
    assert np.allclose(chunk[0, :, 0].numpy(), played, atol=1e-6)
    _, cov = policy.trajectory(steps)
    # the conditional spread is the demonstrations' noise (0.05) plus a little model error
    assert 0.03 < float(cov[:, 0, 0].sqrt().median()) < 0.1


def test_one_component_conditional_is_gaussian_conditioning():
    """K = 1: E[y | t] = mu_y + S_yt / S_tt (t - mu_t) and Cov[y | t] = S_yy - S_yt S_ty / S_tt,
    with the samples' moments S."""
    gen = np.random.default_rng(2)
    t = gen.uniform(0, 3, 500)
    y = np.stack([0.5 * t, -t + 1.0, 0.2 * t], 1) + gen.multivariate_normal(
        np.zeros(3), [[0.04, 0.01, 0.0], [0.01, 0.09, 0.02], [0.0, 0.02, 0.01]], 500
    )
    model = VectorGMM(1, reg=0.0).fit(t, y)
    z = np.concatenate([t[:, None], y], 1)
    mu, s = z.mean(0), np.cov(z.T, bias=True)
    q = np.array([-0.5, 1.0, 2.5])
    mean, cov = model.regress(q)
    assert np.allclose(mean.numpy(), mu[1:] + np.outer(q - mu[0], s[1:, 0] / s[0, 0]), atol=1e-10)
    expected = s[1:, 1:] - np.outer(s[1:, 0], s[0, 1:]) / s[0, 0]
    assert np.allclose(cov.numpy(), np.broadcast_to(expected, (3, 3, 3)), atol=1e-10)


def test_bic_picks_the_true_number_of_components():
    gen = np.random.default_rng(3)
    centres = [(0.0, 0.0, 5.0), (2.0, 5.0, -5.0), (4.0, -5.0, 0.0)]
    t = np.concatenate([c[0] + 0.1 * gen.standard_normal(200) for c in centres])
    y = np.concatenate([np.array(c[1:]) + 0.3 * gen.standard_normal((200, 2)) for c in centres])
    best, table = select_by_bic(t, y, range(1, 7))
    assert best.n_components == 3
    bics = [row["bic"] for row in table]
    assert int(np.argmin(bics)) == 2 and [row["n_components"] for row in table] == list(range(1, 7))
    assert best.bic(t, y) == pytest.approx(bics[2])


def test_fit_writes_policy_and_summary_and_round_trips(episodes, tmp_path):
    policy = fit_gmr_policy(episodes, None, candidates=(1, 2, 3), out=tmp_path / "run")
    summary = json.loads((tmp_path / "run" / "fit_summary.json").read_text())
    assert (
        summary["n_components"]
        == policy.gmm.n_components
        == 3 - np.argmin([r["bic"] for r in summary["bic_table"]][::-1])
    )
    assert summary["n_episodes"] == 6 and summary["n_samples"] == 180 and summary["selected_by"] == "bic"
    loaded = load_policy(tmp_path / "run" / "policy")
    assert isinstance(loaded, GMRPolicy) and loaded.name == "gmr" and loaded.policy_type == "manidp.gmr"
    assert loaded.config == policy.config and loaded.time_range == policy.time_range
    a = np.stack([policy.select_action(_obs()) for _ in range(35)])
    b = np.stack([loaded.select_action(_obs()) for _ in range(35)])
    assert np.array_equal(a, b)
    assert np.array_equal(a[29], a[34])  # after the demonstrations' end the policy holds the last target
    assert ((a[:, [6, 13]] >= 0) & (a[:, [6, 13]] <= 1)).all()
    loaded.reset()  # time restarts
    assert np.array_equal(loaded.select_action(_obs()), a[0])
    with pytest.raises(ValueError, match="no guidance"):
        load_policy(tmp_path / "run" / "policy", guidance="on")


def test_object_offset_moves_both_end_effectors_through_ik(episodes, tmp_path):
    policy = fit_gmr_policy(episodes, 2, object_offset="ik")
    assert np.allclose(policy.object_reference, OBJECT_START, atol=0.02)
    shift = np.array([0.01, -0.015, 0.0])
    moved = np.stack([policy.select_action(_obs(policy.object_reference + shift)) for _ in range(30)])
    plain = policy.actions(np.arange(30))
    arm = DualArm.aloha()
    for pm, pp in zip(arm.fk(torch.from_numpy(moved)), arm.fk(torch.from_numpy(plain)), strict=True):
        assert torch.allclose(pm[:, :3, 3] - pp[:, :3, 3], torch.from_numpy(shift).expand(30, 3), atol=1e-4)
        # pitch and roll kept: the gripper's x axis keeps its height, its z axis turns about world z only
        assert torch.allclose(pm[:, 2, :3], pp[:, 2, :3], atol=1e-4)
        turn = rotation_error(pm[:, :3, :3], pp[:, :3, :3]).norm(dim=-1)
        assert float(turn.max()) < np.radians(5.0)  # the yaw follows the hand's new azimuth
    assert np.abs(moved - plain).max() < 0.2  # no wrist flip
    # the offset is the first observation's: a later object motion does not move the hands
    policy.reset()
    first = policy.select_action(_obs(policy.object_reference + shift))
    assert np.allclose(first, moved[0])
    assert np.allclose(policy.select_action(_obs(OBJECT_START + 0.1)), moved[1])
    policy.save_pretrained(tmp_path / "ik")
    again = load_policy(tmp_path / "ik")
    assert np.array_equal(again.select_action(_obs(policy.object_reference + shift)), moved[0])


def test_default_is_the_papers_five_components(episodes, tmp_path):
    policy = fit_gmr_policy(episodes, out=tmp_path)
    assert policy.gmm.n_components == 5 and policy.fit_info["selected_by"] == "given"
    assert [r["n_components"] for r in policy.fit_info["bic_table"]] == [5]


def test_compute_loss_is_the_negative_mean_log_likelihood(episodes):
    policy = fit_gmr_policy(episodes, 2)
    q = synthetic_joint_trajectory(DualArm.aloha().home.numpy(), steps=30, seed=0)
    t = np.arange(30) / 10.0
    batch = {"time": torch.from_numpy(t.reshape(3, 10)), "action": torch.from_numpy(q.reshape(3, 10, 14))}
    loss = policy.compute_loss(batch)
    assert loss.ndim == 0
    assert float(loss) == pytest.approx(-policy.gmm.log_likelihood(t, q) / 30, rel=1e-12)
    with pytest.raises(InvalidInputError, match="time"):
        policy.compute_loss({"action": batch["action"]})


def test_bad_inputs_are_refused_clearly(episodes, tmp_path):
    q = synthetic_joint_trajectory(DualArm.aloha().home.numpy(), steps=20, seed=1)
    bad = q.copy()
    bad[7, 3] = np.nan
    write_episode(tmp_path / "nan.hdf5", q, action=bad)
    with pytest.raises(InvalidInputError, match=r"nan\.hdf5.*NaN.*step 7, entry 3"):
        fit_gmr_policy([tmp_path / "nan.hdf5"], 2)
    with pytest.raises(ShapeError, match=r"\(T, 14\)"):
        fit_gmr_policy([q[:, :12]], 2)
    with pytest.raises(InvalidInputError, match="n_components"):
        fit_gmr_policy(episodes, 0)
    with pytest.raises(InvalidInputError, match="n_components"):
        VectorGMM(0)
    with pytest.raises(InvalidInputError, match="object_offset"):
        GMRConfig(object_offset="cartesian")
    with pytest.raises(InvalidInputError, match="object_state"):
        fit_gmr_policy([q], 2, object_offset="ik")  # arrays carry no object position
    with pytest.raises(FileFormatError, match="not a folder"):
        fit_gmr_policy(tmp_path / "missing", 2)
    folder = fit_gmr_policy(episodes, 2).save_pretrained(tmp_path / "p")
    meta = json.loads((folder / "config.json").read_text())
    del meta["fit"]["time_range"]
    (folder / "config.json").write_text(json.dumps(meta))
    with pytest.raises(FileFormatError, match="time_range"):
        load_policy(folder)
