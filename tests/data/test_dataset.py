import h5py
import numpy as np
import pytest
import torch

from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.data.dataset import EpisodeWindows, bme_features, episode_files, load_episode, split_episodes
from manidp.data.normalizer import MinMaxNormalizer
from manidp.errors import FileFormatError, ShapeError
from manidp.robot import DualArm


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("episodes")
    arm = DualArm.aloha()
    for k, steps in enumerate((20, 25, 30)):
        q = synthetic_joint_trajectory(arm.home.numpy(), steps=steps, seed=k)
        extra = {
            "/observations/object_state": np.arange(steps * 2, dtype=float).reshape(steps, 2),
            "/observations/bme": arm.bam(torch.from_numpy(q)).numpy(),
        }
        write_episode(root / f"episode_{k:04d}.hdf5", q, action=q + 0.01 * k, extra=extra)
    write_episode(root / "no_bme.hdf5", synthetic_joint_trajectory(arm.home.numpy(), steps=12, seed=9))
    return root


def test_windows_cover_every_step_with_edge_padding(folder):
    eps = [load_episode(p) for p in episode_files(folder)[:3]]
    data = EpisodeWindows(eps, horizon=16, n_obs_steps=2, n_action_steps=8)
    # starts from -(n_obs - 1) to T - horizon + n_action - 1, per episode
    assert len(data) == sum(len(e) - 16 + 7 + 1 + 1 for e in eps)
    first = data[0]
    assert first["obs/qpos"].shape == (2, 14) and first["action"].shape == (16, 14)
    assert first["obs/bme_log"].shape == (2, 6) and first["obs/object_state"].shape == (2, 2)
    ep = eps[0]
    # the first window starts one step before the episode: its first element repeats step 0
    np.testing.assert_allclose(first["action"][0].numpy(), ep.action[0], rtol=1e-6)
    np.testing.assert_allclose(first["action"][1].numpy(), ep.action[0], rtol=1e-6)
    np.testing.assert_allclose(first["action"][2].numpy(), ep.action[1], rtol=1e-6)
    last = data[len(data) - 1]  # the last window runs past the end: it repeats the last step
    np.testing.assert_allclose(last["action"][-1].numpy(), eps[-1].action[-1], rtol=1e-6)


def test_bme_is_computed_for_files_without_it(folder):
    with pytest.raises(FileFormatError, match="no /observations/bme"):
        load_episode(folder / "no_bme.hdf5")
    ep = load_episode(folder / "no_bme.hdf5", robot="aloha", kind="bam")
    np.testing.assert_allclose(ep.bme, DualArm.aloha().bam(torch.from_numpy(ep.qpos)).numpy())
    assert bme_features(ep.bme).shape == (12, 6)


def test_split_is_by_episode_and_deterministic(folder):
    files = episode_files(folder)
    train, val = split_episodes(files, 0.25, seed=1)
    assert set(train).isdisjoint(val) and sorted(train + val) == files and len(val) == 1
    assert split_episodes(files, 0.25, seed=1) == (train, val)


def test_normalizer_maps_to_unit_range_and_back():
    data = np.random.default_rng(0).normal(size=(50, 4)) * [1.0, 10.0, 0.1, 0.0] + [0.0, 5.0, -1.0, 3.0]
    norm = MinMaxNormalizer.fit(data)
    y = norm.normalize(data)
    assert y[:, :3].min() == pytest.approx(-1.0) and y[:, :3].max() == pytest.approx(1.0)
    assert np.all(y[:, 3] == 0.0)  # the constant dimension maps to 0
    np.testing.assert_allclose(norm.unnormalize(y), data, atol=1e-12)
    yt = norm.normalize(torch.from_numpy(data))
    np.testing.assert_allclose(norm.unnormalize(yt).numpy(), data, atol=1e-12)
    again = MinMaxNormalizer.from_dict(norm.to_dict())
    np.testing.assert_array_equal(again.minimum, norm.minimum)
    with pytest.raises(ShapeError, match=r"\(\.\.\., 4\)"):
        norm.normalize(np.zeros((2, 3)))
    with pytest.raises(FileFormatError):
        MinMaxNormalizer.from_dict({"type": "zscore"})


def test_missing_datasets_are_named(tmp_path):
    with h5py.File(tmp_path / "bad.hdf5", "w") as f:
        f.create_dataset("/observations/qpos", data=np.zeros((3, 14)))
    with pytest.raises(FileFormatError, match=r"lacks the dataset\(s\) \['/action'\]"):
        load_episode(tmp_path / "bad.hdf5")
