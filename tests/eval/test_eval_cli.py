"""`manidp eval`'s safety flags: --max-step without --safety is refused before anything is loaded
(it was silently ignored)."""

import pytest

from manidp.cli import main


def test_max_step_without_safety_is_refused_in_one_line(tmp_path, capsys):
    argv = ["eval", "--task", "box_lifting", "--policy", str(tmp_path / "none"), "--out", str(tmp_path / "e")]
    rc = main([*argv, "--max-step", "0.01"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "--max-step 0.01 needs --safety ROBOT" in err
    assert not (tmp_path / "e").exists()


def test_seed_base_picks_the_episode_seeds(tmp_path, capsys, monkeypatch):
    """--seed-base moves the episodes off the test seeds (e.g. onto validation seeds); without it
    they stay on the test seeds."""
    import types

    import manidp.eval
    import manidp.policies
    from manidp.eval.policy_eval import EVAL_SEED

    probe = types.SimpleNamespace(name="dp", config=types.SimpleNamespace(cameras=(), image_size=(240, 320)))
    monkeypatch.setattr(manidp.policies, "load_policy", lambda *a, **k: probe)
    seen = []

    def fake_evaluate(factory, cfg):
        seen.append(cfg.seeds)
        return {"msr": 0.0, "episodes": cfg.episodes, "tci_mean": 0.0, "tci_std": 0.0}

    monkeypatch.setattr(manidp.eval, "evaluate_policy", fake_evaluate)
    argv = ["eval", "--task", "box_lifting", "--policy", str(tmp_path), "--episodes", "3"]
    assert main([*argv, "--out", str(tmp_path / "a"), "--seed-base", "45000"]) == 0
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    assert seen == [[45000, 45001, 45002], [EVAL_SEED, EVAL_SEED + 1, EVAL_SEED + 2]]
    with pytest.raises(SystemExit) as bad:  # argparse: one line naming the flag
        main([*argv, "--out", str(tmp_path / "c"), "--seed-base", "-1"])
    assert bad.value.code == 2 and "--seed-base: expected an integer >= 0" in capsys.readouterr().err


def _demos(folder, seeds, task="box_lifting"):
    import h5py

    folder.mkdir()
    for i, seed in enumerate(seeds):
        with h5py.File(folder / f"episode_{i:04d}.hdf5", "w") as f:
            f.attrs["seed"], f.attrs["task"] = seed, task
    return folder


def test_seeds_of_a_demos_folder_are_the_training_seeds(tmp_path, capsys, monkeypatch):
    """--seeds-of runs the policy on the seeds its demonstrations were recorded on, in episode
    order, the first --episodes of them; with --seed-base, or a folder of another task, it is refused."""
    import types

    import manidp.eval
    import manidp.policies

    probe = types.SimpleNamespace(name="dp", config=types.SimpleNamespace(cameras=(), image_size=(240, 320)))
    monkeypatch.setattr(manidp.policies, "load_policy", lambda *a, **k: probe)
    seen = []

    def fake_evaluate(factory, cfg):
        seen.append((cfg.seeds, cfg.identity("dp").get("seeds")))
        return {"msr": 0.0, "episodes": len(cfg.seeds), "tci_mean": 0.0, "tci_std": 0.0}

    monkeypatch.setattr(manidp.eval, "evaluate_policy", fake_evaluate)
    demos = _demos(tmp_path / "demos", [2, 4, 9])
    argv = ["eval", "--task", "box_lifting", "--policy", str(tmp_path), "--seeds-of", str(demos)]
    assert main([*argv, "--out", str(tmp_path / "a"), "--episodes", "2"]) == 0
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    assert seen == [([2, 4], [2, 4]), ([2, 4, 9], [2, 4, 9])]  # the seeds are part of the folder's identity

    assert main([*argv, "--out", str(tmp_path / "c"), "--seed-base", "45000"]) == 2
    assert "--seeds-of and --seed-base both choose the seeds" in capsys.readouterr().err
    towel = _demos(tmp_path / "towel", [1], task="towel_hanging")
    argv[argv.index(str(demos))] = str(towel)
    assert main([*argv, "--out", str(tmp_path / "d")]) == 2
    assert "its episodes are of task 'towel_hanging', not --task 'box_lifting'" in capsys.readouterr().err


def test_a_seed_list_must_hold_distinct_seeds():
    from manidp.errors import InvalidInputError
    from manidp.eval import EvalConfig

    with pytest.raises(InvalidInputError, match="distinct seeds"):
        EvalConfig(task="box_lifting", seed_list=(3, 3)).check()
