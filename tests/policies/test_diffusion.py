import numpy as np
import pytest
import torch

from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.data.dataset import EpisodeWindows, load_episode
from manidp.errors import FileFormatError, ShapeError
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy
from manidp.policies.diffusion.unet import ConditionalUnet1D
from manidp.robot import DualArm

TINY = dict(down_dims=(16, 32), step_embed_dim=16, obs_dims={"qpos": 14, "bme_log": 6, "object_state": 0})


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("eps")
    arm = DualArm.aloha()
    eps = []
    for k in range(2):
        q = synthetic_joint_trajectory(arm.home.numpy(), steps=30, seed=k)
        write_episode(
            root / f"e{k}.hdf5", q, extra={"/observations/bme": arm.bam(torch.from_numpy(q)).numpy()}
        )
        eps.append(load_episode(root / f"e{k}.hdf5"))
    return EpisodeWindows(eps, horizon=16, n_obs_steps=2, n_action_steps=8)


def _policy(dataset, **kw) -> DiffusionPolicy:
    torch.manual_seed(0)
    return DiffusionPolicy(DiffusionConfig(**{**TINY, **kw}), DiffusionPolicy.fit_normalizers(dataset))


def _batch(dataset, n=16):
    items = [dataset[i] for i in range(n)]
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}


def _obs(batch):
    return {k: v for k, v in batch.items() if k.startswith("obs/")}


def test_unet_shapes_and_presets():
    net = ConditionalUnet1D(14, 40, (64, 128, 256))
    assert net(torch.randn(3, 16, 14), torch.tensor([7]), torch.randn(3, 40)).shape == (3, 16, 14)
    n_params = sum(p.numel() for p in net.parameters())
    assert 4e6 < n_params < 6e6  # the CPU preset of DESIGN (about 5.5 M)


def test_only_the_trained_prediction_type_is_accepted():
    """The loss regresses the noise: a config asking the sampler for x0 or v would sample noise."""
    for other in ("sample", "v_prediction"):
        with pytest.raises(ValueError, match="prediction_type must be 'epsilon'"):
            DiffusionConfig(**TINY, prediction_type=other)
    assert DiffusionConfig(**TINY).prediction_type == "epsilon"


def test_loss_falls_when_overfitting_one_batch(dataset):
    policy = _policy(dataset, down_dims=(32, 64))
    batch = _batch(dataset)
    opt = torch.optim.Adam(policy.model.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        first = np.mean(
            [float(policy.compute_loss(batch, torch.Generator().manual_seed(s))) for s in range(5)]
        )
    for _ in range(200):
        opt.zero_grad()
        policy.compute_loss(batch, gen).backward()
        opt.step()
    with torch.no_grad():
        last = np.mean(
            [float(policy.compute_loss(batch, torch.Generator().manual_seed(s))) for s in range(5)]
        )
    assert last < 0.7 * first  # measured: 1.14 -> 0.63 after 200 steps


def test_sampling_shape_range_and_seed(dataset):
    policy = _policy(dataset)
    obs = _obs(_batch(dataset, 2))
    a = policy.sample_normalized(obs, torch.Generator().manual_seed(3))
    b = policy.sample_normalized(obs, torch.Generator().manual_seed(3))
    assert a.shape == (2, 16, 14) and torch.equal(a, b)
    assert float(a.abs().max()) <= 1.0 + 1e-6  # clipped samples stay in the normalised range
    assert policy.predict_action_chunk(obs, torch.Generator().manual_seed(3)).shape == (2, 16, 14)


def test_select_action_queues_a_chunk(dataset):
    policy = _policy(dataset)
    arm = DualArm.aloha()
    obs = {"qpos": arm.home.numpy(), "bme": arm.bam(arm.home).numpy()}
    first = policy.select_action(obs, torch.Generator().manual_seed(0))
    assert first.shape == (14,) and len(policy._queue) == 7
    policy.reset()
    assert len(policy._queue) == 0


def test_save_and_load_round_trip_and_refuse_other_configs(dataset, tmp_path):
    policy = _policy(dataset)
    policy.save_pretrained(tmp_path / "p")
    loaded = DiffusionPolicy.from_pretrained(tmp_path / "p")
    obs = _obs(_batch(dataset, 1))
    assert torch.equal(
        policy.sample_normalized(obs, torch.Generator().manual_seed(0)),
        loaded.sample_normalized(obs, torch.Generator().manual_seed(0)),
    )
    other = _policy(dataset, down_dims=(16, 48))
    other.save_pretrained(tmp_path / "q")
    (tmp_path / "p" / "model.safetensors").write_bytes((tmp_path / "q" / "model.safetensors").read_bytes())
    with pytest.raises(FileFormatError, match="do not match its config"):
        DiffusionPolicy.from_pretrained(tmp_path / "p")
    with pytest.raises(FileFormatError, match=r"no config\.json|not a policy folder"):
        DiffusionPolicy.from_pretrained(tmp_path / "missing")


CAMERA = dict(
    cameras=("top",), image_size=(32, 40), vision_width=16, vision_keypoints=4, vision_feature_dim=8
)


@pytest.fixture(scope="module")
def image_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("image_eps")
    arm = DualArm.aloha()
    q = synthetic_joint_trajectory(arm.home.numpy(), steps=20, seed=3)
    frames = np.random.default_rng(0).integers(0, 255, size=(20, 32, 40, 3), dtype=np.uint8)
    extra = {"/observations/bme": arm.bam(torch.from_numpy(q)).numpy(), "/observations/images/top": frames}
    write_episode(root / "e.hdf5", q, extra=extra)
    with pytest.raises(FileFormatError, match="cameras are"):
        load_episode(root / "e.hdf5", cameras=("wrist",))
    return EpisodeWindows([load_episode(root / "e.hdf5", cameras=("top",))], horizon=16, n_obs_steps=2)


def test_camera_policy_trains_its_encoder_samples_and_round_trips(image_dataset, tmp_path):
    policy = _policy(image_dataset, **CAMERA)
    batch = _batch(image_dataset, 4)
    assert batch["obs/images/top"].shape == (4, 2, 32, 40, 3) and batch["obs/images/top"].dtype == torch.uint8
    loss = policy.compute_loss(batch, torch.Generator().manual_seed(0))
    loss.backward()
    enc = [p for n, p in policy.model.named_parameters() if n.startswith("obs_encoder.")]
    assert enc and all(p.grad is not None and p.grad.abs().sum() > 0 for p in enc[:3])
    obs = _obs(batch)
    a = policy.sample_normalized(obs, torch.Generator().manual_seed(1))
    assert a.shape == (4, 16, 14) and policy.model.training  # sampling restores the mode
    # centre crop at sampling: the same seed gives the same chunk
    assert torch.equal(a, policy.sample_normalized(obs, torch.Generator().manual_seed(1)))
    ep = image_dataset.episodes[0]
    env_obs = {"qpos": ep.qpos[0], "bme": ep.bme[0], "images": {"top": ep.images["top"][0]}}
    policy.reset()
    assert policy.select_action(env_obs).shape == (14,)
    with pytest.raises(ShapeError, match="camera 'top'"):
        policy.select_action({"qpos": ep.qpos[0], "bme": ep.bme[0]})
    loaded = DiffusionPolicy.from_pretrained(policy.save_pretrained(tmp_path / "cam"))
    assert loaded.config.cameras == ("top",)
    b = loaded.sample_normalized(obs, torch.Generator().manual_seed(1))
    assert torch.allclose(a, b, atol=1e-6)
