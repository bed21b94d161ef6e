"""Bad invocations and corrupt files: every one exits with status 2 and one line on stderr that
names the input, never a traceback (issue 10). Commands run in-process through `manidp.cli.main`."""

import json
import shutil

import h5py
import numpy as np
import pytest
import torch

from manidp.cli import main

TRAIN = ["--down-dims", "8,16", "--steps", "2", "--batch-size", "4", "--warmup-steps", "0"]
TRAIN += ["--checkpoint-every", "2", "--log-every", "2", "--robot", "aloha"]


def run(argv, capsys):
    """(exit status, stdout, stderr) of `manidp ARGV`."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Three synthetic episodes, a tiny DP policy (with its checkpoint) and an SPD-GMR profile."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("cli_errors")
    for k in range(3):
        out = root / "eps" / f"episode_{k:04d}.hdf5"
        assert main(["synth-episode", "--out", str(out), "--seed", str(k), "--steps", "30"]) == 0
    assert main(["train", "--data", str(root / "eps"), "--out", str(root / "dp"), *TRAIN]) == 0
    argv = ["fit-bme", "--data", str(root / "eps"), "--robot", "aloha", "--components", "2"]
    assert main([*argv, "--select", "first:3", "--out", str(root / "profile.json")]) == 0
    (root / "a_file").write_text("not a folder\n")
    torch.set_num_threads(before)
    return root


def _copy(files, tmp, name):
    shutil.copytree(files / name, tmp / name)
    return tmp / name


def _episodes(files, tmp, change):
    """A copy of the episodes folder with `change(h5py.File)` applied to its last episode."""
    eps = _copy(files, tmp, "eps")
    with h5py.File(eps / "episode_0002.hdf5", "r+") as f:
        change(f)
    return eps


def _replace(f, key, value):
    del f[key]
    f[key] = value


def _profile(files, tmp, edit):
    data = json.loads((files / "profile.json").read_text())
    edit(data)
    path = tmp / "bad_profile.json"
    path.write_text(json.dumps(data))  # json writes NaN as the bare token NaN, as a user's tool may
    return path


def _train(files, tmp, data=None, out=None, *extra):
    return ["train", "--data", data or files / "eps", "--out", out or tmp / "run", *TRAIN, *extra]


def _eval(policy, tmp, *extra):
    return [
        "eval",
        "--task",
        "box_lifting",
        "--policy",
        policy,
        "--episodes",
        "1",
        "--out",
        tmp / "ev",
        *extra,
    ]


def _dp_with(files, tmp, name, content):
    dp = _copy(files, tmp, "dp")
    (dp / "policy" / name).write_bytes(content)
    return dp / "policy"


def _checkpoint_with(files, tmp, name, content):
    dp = _copy(files, tmp, "dp")
    (dp / "checkpoint" / name).write_bytes(content)
    return _train(files, tmp, None, dp, "--resume")


def _nan_priors(d):
    d["priors"][0] = float("nan")


def _eval_folder_of_another_policy(files, tmp):
    from manidp.eval.policy_eval import EvalConfig

    ident = EvalConfig(task="box_lifting", policy_source={"policy_files_sha256": "0" * 64}).identity("dp")
    (tmp / "ev").mkdir()
    (tmp / "ev" / "eval_config.json").write_text(json.dumps(ident))
    return _eval(files / "dp" / "policy", tmp)


def _demos_folder_of_another_task(tmp):
    (tmp / "d").mkdir()
    (tmp / "d" / "summary.json").write_text(
        json.dumps({"task": "plate_wiping", "posture": "mixed", "cameras": []})
    )
    return ["demos", "--task", "box_lifting", "--n", "1", "--out", tmp / "d"]


# (id, argv builder (files, tmp) -> argv, text the one-line message must contain)
CASES = [
    # values checked at parse time
    (
        "train-steps-0",
        lambda f, t: [*_train(f, t), "--steps", "0"],
        "argument --steps: expected a positive integer",
    ),
    ("train-steps-negative", lambda f, t: [*_train(f, t), "--steps", "-5"], "argument --steps"),
    ("train-batch-size-0", lambda f, t: [*_train(f, t), "--batch-size", "0"], "argument --batch-size"),
    (
        "train-checkpoint-every-0",
        lambda f, t: [*_train(f, t), "--checkpoint-every", "0"],
        "--checkpoint-every",
    ),
    ("train-log-every-0", lambda f, t: [*_train(f, t), "--log-every", "0"], "--log-every"),
    (
        "train-lr-nan",
        lambda f, t: [*_train(f, t), "--lr", "nan"],
        "argument --lr: expected a finite number > 0",
    ),
    ("train-lr-negative", lambda f, t: [*_train(f, t), "--lr", "-1e-4"], "argument --lr"),
    ("train-warmup-negative", lambda f, t: [*_train(f, t), "--warmup-steps", "-1"], "--warmup-steps"),
    (
        "train-down-dims-abc",
        lambda f, t: [*_train(f, t), "--down-dims", "32,abc"],
        "--down-dims: expected comma",
    ),
    ("train-down-dims-zero", lambda f, t: [*_train(f, t), "--down-dims", "0,16"], "'0,16'"),
    ("train-scale-nan", lambda f, t: [*_train(f, t), "--scale", "nan"], "argument --scale"),
    (
        "train-robot-unknown",
        lambda f, t: [*_train(f, t), "--robot", "ur5"],
        "argument --robot: invalid choice",
    ),
    ("train-resume-and-overwrite", lambda f, t: [*_train(f, t), "--resume", "--overwrite"], "--overwrite"),
    (
        "validate-task-episodes-0",
        lambda f, t: ["validate-task", "box_lifting", "--episodes", "0"],
        "--episodes",
    ),
    ("validate-task-replays-0", lambda f, t: ["validate-task", "box_lifting", "--replays", "0"], "--replays"),
    (
        "demos-n-negative",
        lambda f, t: ["demos", "--task", "box_lifting", "--n", "-3", "--out", t],
        "argument --n",
    ),
    ("demos-workers-0", lambda f, t: ["demos", "--task", "x", "--workers", "0", "--out", t], "--workers"),
    (
        "render-height-0",
        lambda f, t: ["render", f / "eps/episode_0000.hdf5", "--out", t / "v.mp4", "--height", "0"],
        "--height",
    ),
    (
        "render-width-abc",
        lambda f, t: ["render", f / "eps/episode_0000.hdf5", "--out", t / "v.mp4", "--width", "w"],
        "--width",
    ),
    ("eval-scale-negative", lambda f, t: [*_eval(f / "dp/policy", t), "--scale", "-1"], "argument --scale"),
    ("eval-scale-inf", lambda f, t: [*_eval(f / "dp/policy", t), "--scale", "inf"], "argument --scale"),
    ("eval-episodes-0", lambda f, t: [*_eval(f / "dp/policy", t), "--episodes", "0"], "argument --episodes"),
    ("eval-video-negative", lambda f, t: [*_eval(f / "dp/policy", t), "--video", "-2"], "argument --video"),
    (
        "fit-bme-components-0",
        lambda f, t: ["fit-bme", "--npz", t / "x.npz", "--out", t / "m.json", "--components", "0"],
        "--components",
    ),
    (
        "fit-bme-reg-nan",
        lambda f, t: ["fit-bme", "--npz", t / "x.npz", "--out", t / "m.json", "--reg", "nan"],
        "--reg",
    ),
    (
        "synth-episode-steps-0",
        lambda f, t: ["synth-episode", "--out", t / "e.hdf5", "--steps", "0"],
        "--steps",
    ),
    ("synth-bme-demos-0", lambda f, t: ["synth-bme", "--out", t / "b.npz", "--demos", "0"], "--demos"),
    (
        "analyze-direction-nan",
        lambda f, t: ["analyze", f / "eps/episode_0000.hdf5", "--out", t, "--direction", "nan,0,0"],
        "'nan,0,0'",
    ),
    (
        "analyze-direction-zero",
        lambda f, t: ["analyze", f / "eps/episode_0000.hdf5", "--out", t, "--direction", "0,0,0"],
        "'0,0,0'",
    ),
    ("demo-components-0", lambda f, t: ["demo", "--out", t, "--components", "0"], "--components"),
    # corrupt or mismatched files
    (
        "eval-truncated-safetensors",
        lambda f, t: _eval(_dp_with(f, t, "model.safetensors", b"\x10\x00"), t),
        "model.safetensors is not a readable safetensors file",
    ),
    (
        "eval-truncated-config",
        lambda f, t: _eval(_dp_with(f, t, "config.json", b'{"type": "manidp.diff'), t),
        "config.json is not valid JSON",
    ),
    (
        "eval-config-unknown-key",
        lambda f, t: _eval(
            _dp_with(
                f,
                t,
                "config.json",
                (f / "dp/policy/config.json").read_bytes().replace(b'"horizon"', b'"horizn"'),
            ),
            t,
        ),
        "config.json holds a bad policy config",
    ),
    ("eval-missing-policy", lambda f, t: _eval(t / "nowhere", t), "nowhere has no config.json"),
    (
        "eval-dp-guidance-on-no-profile",
        lambda f, t: [*_eval(f / "dp/policy", t), "--guidance", "on"],
        "is a DP folder: guidance 'on' needs profile=",
    ),
    (
        "eval-dp-scale-without-guidance",
        lambda f, t: [*_eval(f / "dp/policy", t), "--scale", "1"],
        "need guidance 'on'",
    ),
    (
        "eval-profile-nan-priors",
        lambda f, t: [
            *_eval(f / "dp/policy", t),
            "--guidance",
            "on",
            "--profile",
            _profile(f, t, _nan_priors),
        ],
        "bad_profile.json: SPDGMM priors must be finite",
    ),
    (
        "eval-profile-unknown-key",
        lambda f, t: [
            *_eval(f / "dp/policy", t),
            "--guidance",
            "on",
            "--profile",
            _profile(f, t, lambda d: d["config"].update(colour=1)),
        ],
        "bad_profile.json is not a valid SPDGMM file",
    ),
    (
        "eval-profile-missing",
        lambda f, t: [*_eval(f / "dp/policy", t), "--guidance", "on", "--profile", t / "none.json"],
        "none.json",
    ),
    ("eval-folder-of-another-policy", _eval_folder_of_another_policy, "policy_source"),
    (
        "eval-unknown-task",
        lambda f, t: ["eval", "--task", "nosuch", "--policy", f / "dp/policy", "--out", t / "e"],
        "unknown task 'nosuch'",
    ),
    (
        "eval-out-is-a-file",
        lambda f, t: [*_eval(f / "dp/policy", t)[:-2], "--out", f / "a_file"],
        "a_file is a file",
    ),
    (
        "train-resume-truncated-state",
        lambda f, t: _checkpoint_with(f, t, "state.json", b'{"step": 2, "sch'),
        "nothing to resume: only incomplete",
    ),
    (
        "train-resume-truncated-optimizer",
        lambda f, t: _checkpoint_with(f, t, "optimizer.pt", b"PK\x03\x04"),
        "optimizer.pt is not a readable optimizer state",
    ),
    (
        "train-resume-truncated-model",
        lambda f, t: _checkpoint_with(f, t, "model.safetensors", b"\x00"),
        "model.safetensors is not a readable safetensors file",
    ),
    (
        "train-resume-other-lr",
        lambda f, t: [*_train(f, t, None, _copy(f, t, "dp"), "--resume"), "--lr", "3e-4"],
        "lr 0.0001 -> 0.0003",
    ),
    (
        "train-rerun-without-resume",
        lambda f, t: _train(f, t, None, _copy(f, t, "dp")),
        "pass --resume to continue it, --overwrite",
    ),
    ("train-nothing-to-resume", lambda f, t: [*_train(f, t), "--resume"], "nothing to resume"),
    (
        "train-qpos-wrong-width",
        lambda f, t: _train(
            f, t, _episodes(f, t, lambda h: _replace(h, "/observations/qpos", np.zeros((30, 10)))), None
        ),
        "episode_0002.hdf5: /observations/qpos",
    ),
    (
        "train-action-wrong-width",
        lambda f, t: _train(
            f, t, _episodes(f, t, lambda h: _replace(h, "/action", np.zeros((30, 12)))), None
        ),
        "episode_0002.hdf5: /action has 12 values per step, expected 14",
    ),
    (
        "train-nan-bme",
        lambda f, t: _train(
            f,
            t,
            _episodes(
                f, t, lambda h: h.create_dataset("/observations/bme", data=np.full((30, 3, 3), np.nan))
            ),
            None,
        ),
        "episode_0002.hdf5: /observations/bme holds NaN",
    ),
    (
        "train-huge-action",
        lambda f, t: _train(
            f, t, _episodes(f, t, lambda h: _replace(h, "/action", np.full((30, 14), 1e30))), None
        ),
        "episode_0002.hdf5: /action holds values beyond",
    ),
    (
        "train-not-hdf5",
        lambda f, t: _train(f, t, _episodes_not_hdf5(f, t), None),
        "episode_0001.hdf5 is not a readable HDF5 file",
    ),
    (
        "train-data-missing",
        lambda f, t: _train(f, t, t / "nodata", None),
        "nodata does not exist",
    ),
    ("train-out-is-a-file", lambda f, t: _train(f, t, None, f / "a_file"), "a_file is a file, not a folder"),
    ("train-out-under-a-file", lambda f, t: _train(f, t, None, f / "a_file" / "run"), "a_file/run"),
    (
        "train-manidp-without-profile",
        lambda f, t: [*_train(f, t), "--policy", "manidp"],
        "--policy manidp needs --profile",
    ),
    (
        "train-manidp-bad-profile",
        lambda f, t: [*_train(f, t), "--policy", "manidp", "--profile", _profile(f, t, _nan_priors)],
        "bad_profile.json: SPDGMM priors",
    ),
    ("fit-bme-npz-missing", lambda f, t: ["fit-bme", "--npz", t / "x.npz", "--out", t / "m.json"], "x.npz"),
    (
        "fit-bme-empty-folder",
        lambda f, t: ["fit-bme", "--data", t, "--robot", "aloha", "--out", t / "m.json"],
        "is neither a folder of .hdf5 episodes nor a LeRobot dataset",
    ),
    (
        "analyze-not-hdf5",
        lambda f, t: ["analyze", f / "a_file", "--out", t / "a"],
        "a_file is not a readable HDF5 file",
    ),
    (
        "render-not-hdf5",
        lambda f, t: ["render", f / "a_file", "--out", t / "v.mp4"],
        "a_file is not a readable HDF5 file",
    ),
    (
        "render-not-a-demo",
        lambda f, t: ["render", f / "eps/episode_0000.hdf5", "--out", t / "v.mp4"],
        "episode_0000.hdf5 has no 'task' and 'seed'",
    ),
    (
        "demos-out-is-a-file",
        lambda f, t: ["demos", "--task", "box_lifting", "--n", "1", "--out", f / "a_file"],
        "a_file is a file",
    ),
    (
        "demos-folder-of-another-task",
        lambda f, t: _demos_folder_of_another_task(t),
        "task 'plate_wiping' there, 'box_lifting' now",
    ),
    (
        "demos-unknown-task",
        lambda f, t: ["demos", "--task", "nosuch", "--n", "1", "--out", t / "d"],
        "unknown task 'nosuch'",
    ),
]


def _episodes_not_hdf5(files, tmp):
    eps = _copy(files, tmp, "eps")
    (eps / "episode_0001.hdf5").write_bytes(b"\x89HDF\r\n\x1a\n torn")
    return eps


@pytest.mark.parametrize("build, expected", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_gives_one_line_and_status_2(files, tmp_path, capsys, build, expected):
    argv = build(files, tmp_path)
    torch.set_num_threads(1)
    rc, _out, err = run(argv, capsys)
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err[-2000:])
    assert "Traceback" not in err and len(lines) == 1, err[-2000:]
    assert lines[0].startswith("manidp ") and "error: " in lines[0], lines[0]
    assert expected in lines[0], lines[0]


def test_the_table_is_large():
    assert len(CASES) >= 60


def test_a_bug_still_shows_its_traceback(monkeypatch, tmp_path):
    import manidp.cli
    import manidp.cli.analysis

    def broken(args):
        raise TypeError("a bug")

    monkeypatch.setattr(manidp.cli.analysis, "_cmd_synth_episode", broken)
    with pytest.raises(TypeError, match="a bug"):
        manidp.cli.main(["synth-episode", "--out", str(tmp_path / "e.hdf5")])


def test_no_work_is_done_before_a_late_check(files, tmp_path, capsys):
    """train --policy manidp checks its profile before any step (no checkpoint is written)."""
    rc, _, err = run(
        [*_train(files, tmp_path), "--policy", "manidp", "--profile", tmp_path / "none.json"], capsys
    )
    assert rc == 2 and "none.json" in err
    assert not (tmp_path / "run").exists()
