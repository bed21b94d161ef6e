"""Cameras of any recorded size (issue 22): `manidp train --cameras cam_high` on ALOHA recordings
with 480 x 640 frames trains DP and ACT, saves the encoder's input size with the policy, loads it
back and acts on (and serves) full-size frames; bad sizes are one-line errors; configs saved before
the resize mode existed still load."""

import json

import h5py
import numpy as np
import pytest
import torch

from manidp.cli import main
from manidp.policies.loading import load_policy
from manidp.robot import DualArm

FRAME = (480, 640)  # ALOHA's recorded camera frames
SIZE = (60, 80)  # the encoder input of these tests (small, for speed); the default is 240 x 320
TRAIN = ["--robot", "aloha", "--steps", "2", "--batch-size", "2", "--warmup-steps", "0"]
TRAIN += ["--checkpoint-every", "2", "--log-every", "2", "--threads", "1"]
SMALL = {"dp": ["--down-dims", "8,16"], "act": []}  # ACT's cpu preset is small already


def write_aloha_recording(path, steps=30, seed=0, frame=FRAME):
    """An episode as ALOHA's recorder writes it: 50 Hz (no fps attribute), no BME or TCI, raw
    uint8 frames of camera cam_high."""
    rng = np.random.default_rng(seed)
    qpos = DualArm.aloha().home.numpy() + np.cumsum(rng.normal(0, 0.004, (steps, 14)), axis=0)
    with h5py.File(path, "w") as f:
        f.attrs["sim"] = False
        f.attrs["compress"] = False
        f["/observations/qpos"] = qpos
        f["/observations/qvel"] = np.gradient(qpos, 0.02, axis=0)
        f["/action"] = qpos + rng.normal(0, 0.002, qpos.shape)
        f["/observations/images/cam_high"] = rng.integers(0, 256, (steps, *frame, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("aloha_480x640")
    for k in range(2):
        write_aloha_recording(root / f"episode_{k}.hdf5", seed=k)
    return root


def _camera_dp_argv(recordings, out):
    """`manidp train` of a small DP with camera cam_high on `recordings` into `out`."""
    data = ["--data", str(recordings), "--out", str(out)]
    return ["train", *data, *TRAIN, *SMALL["dp"], "--cameras", "cam_high"]


def _obs(frame=FRAME, seed=0):
    home = DualArm.aloha().home.numpy()
    image = np.random.default_rng(seed).integers(0, 256, (*frame, 3), dtype=np.uint8)
    return {
        "qpos": home,
        "bme": DualArm.aloha().bam(torch.from_numpy(home)).numpy(),
        "images": {"cam_high": image},
    }


@pytest.mark.parametrize("policy", ["dp", "act"])
def test_train_on_480x640_frames_saves_loads_and_acts(recordings, tmp_path, policy, capsys):
    out = tmp_path / policy
    argv = ["train", "--data", str(recordings), "--out", str(out), "--policy", policy, *TRAIN, *SMALL[policy]]
    assert main([*argv, "--cameras", "cam_high", "--image-size", ",".join(map(str, SIZE))]) == 0
    assert "trained 2 steps" in capsys.readouterr().out
    stored = json.loads((out / "policy" / "config.json").read_text())["config"]
    assert stored["image_size"] == list(SIZE) and stored["image_resize"] == "crop"
    loaded = load_policy(out / "policy")
    assert loaded.config.image_size == SIZE and loaded.config.cameras == ("cam_high",)
    for frame in (FRAME, SIZE, (720, 1280)):  # as recorded, already at the encoder's size, another camera
        loaded.reset()
        action = loaded.select_action(_obs(frame))
        assert action.shape == (14,) and np.isfinite(action).all()


def test_served_policy_takes_full_size_frames(recordings, tmp_path):
    from manidp.client import PolicyClient, PolicyServerError
    from manidp.deploy.server import PolicyServer, ServerConfig
    from manidp.policies.safety import SafetyLimits

    out = tmp_path / "dp"
    assert main([*_camera_dp_argv(recordings, out), "--image-size", "30,40"]) == 0
    policy = load_policy(out / "policy")
    server = PolicyServer(policy, SafetyLimits.for_robot("aloha"), ServerConfig(port=0, robot="aloha"))
    assert server.warm_up(DualArm.aloha().home.numpy()) > 0
    thread = server.start()
    try:
        with PolicyClient("127.0.0.1", server.port) as client:
            client.reset(seed=0)
            obs = _obs(FRAME)
            remote = client.act({"qpos": obs["qpos"], "object_state": np.zeros(0), "images": obs["images"]})
            # a camera whose frame size changes within the episode: a one-line user error, no crash
            other = _obs((720, 1280))
            with pytest.raises(PolicyServerError, match="images/cam_high is") as err:
                client.act({"qpos": obs["qpos"], "object_state": np.zeros(0), "images": other["images"]})
            assert "internal" not in str(err.value) and "\n" not in str(err.value)
            again = client.act({"qpos": obs["qpos"], "object_state": np.zeros(0), "images": obs["images"]})
            assert np.isfinite(again).all()
    finally:
        server.stop()
        thread.join(5)
    assert remote.shape == (14,) and np.isfinite(remote).all()


def test_encoder_sees_the_same_pixels_in_training_and_at_run_time(recordings, tmp_path):
    """A batch of recorded 480 x 640 windows and the closed-loop path give the encoder the same
    frames; the encoder alone brings them to image_size (one transform for train, eval, serve)."""
    out = tmp_path / "dp"
    stretch = ["--image-size", "30,40", "--image-resize", "stretch"]
    assert main([*_camera_dp_argv(recordings, out), *stretch]) == 0
    policy = load_policy(out / "policy")
    assert policy.config.image_resize == "stretch"
    enc = policy.model.obs_encoder.eval()
    frames = torch.from_numpy(np.random.default_rng(2).integers(0, 256, (1, 2, *FRAME, 3), dtype=np.uint8))
    with torch.no_grad():
        direct = enc({"cam_high": frames})
        from manidp.policies.diffusion.vision import fit_images

        x = fit_images(frames.reshape(-1, *FRAME, 3).permute(0, 3, 1, 2).float() / 255.0, (30, 40), "stretch")
        again = enc({"cam_high": x.reshape(1, 2, 3, 30, 40)})
    torch.testing.assert_close(direct, again, atol=1e-5, rtol=1e-5)


def test_configs_saved_before_the_resize_mode_still_load(recordings, tmp_path):
    out = tmp_path / "dp"
    assert main([*_camera_dp_argv(recordings, out), "--image-size", "30,40"]) == 0
    meta = json.loads((out / "policy" / "config.json").read_text())
    del meta["config"]["image_resize"]  # as written before issue 22
    (out / "policy" / "config.json").write_text(json.dumps(meta))
    policy = load_policy(out / "policy")
    assert policy.config.image_resize == "crop" and policy.config.image_size == (30, 40)
    assert policy.select_action(_obs((30, 40))).shape == (14,)


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        (["--cameras", "cam_high", "--image-size", "0,5"], "argument --image-size: expected the height"),
        (["--cameras", "cam_high", "--image-size", "abc"], "'abc'"),
        (["--cameras", "cam_high", "--image-size", "240"], "'240'"),
        (["--cameras", "cam_high", "--image-size", "2,3,4"], "'2,3,4'"),
        (["--cameras", "cam_high", "--image-resize", "pad"], "argument --image-resize: invalid choice"),
        (["--image-size", "240,320"], "--image-size sets how camera frames are resized: name the cameras"),
    ],
)
def test_bad_image_sizes_give_one_line(recordings, tmp_path, capsys, extra, expected):
    argv = ["train", "--data", str(recordings), "--out", str(tmp_path / "run"), *TRAIN, *extra]
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and expected in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "run" / "policy").exists()
