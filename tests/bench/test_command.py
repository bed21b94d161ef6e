"""`manidp bench` flags: presets and overrides, and bad invocations as one line with exit status 2."""

import pytest

from manidp.bench.config import BenchConfig, preset
from manidp.bench.stage import check_stage, finish_stage, start_stage
from manidp.cli import build_parser, main
from manidp.errors import InvalidInputError, ResumeError
from manidp.sim.tasks import TASKS


def run(argv, capsys):
    try:
        rc = main(["bench", *(str(a) for a in argv)])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["--preset", "fast"], "--preset"),
        (["--tasks", "box_lifting,nope"], "--tasks"),
        (["--tasks", "box_lifting,box_lifting"], "--tasks"),
        (["--methods", "dp,sac"], "--methods"),
        (["--trials", "0"], "--trials"),
        (["--workers", "two"], "--workers"),
        (["--device", "tpu"], "--device"),
        (["--sweep", "lambda=0,1"], "--sweep"),
        (["--sweep", "scale=0,-1"], "--sweep"),
        (["--sweep", "scale=0,0"], "--sweep"),
    ],
)
def test_bad_flags_exit_2_with_one_line(argv, names, capsys):
    rc, out, err = run(argv, capsys)
    assert rc == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1
    assert names in err


def test_flags_map_onto_the_preset():
    args = build_parser().parse_args(
        ["bench", "--preset", "full", "--tasks", "plate_wiping", "--methods", "dp,manidp", "--trials", "7"]
    )
    assert args.tasks == ("plate_wiping",) and args.methods == ("dp", "manidp") and args.trials == 7
    args = build_parser().parse_args(["bench", "--sweep", "scale=0,0.1,2", "--tasks", "all", "--ray"])
    assert args.sweep == [0.0, 0.1, 2.0] and args.tasks == tuple(TASKS) and args.ray == ""


def test_presets():
    full = preset("full")
    full.check()
    assert full.tasks == tuple(TASKS) and set(full.methods) == {"act", "dp", "gmr", "manidp"}
    assert (full.n_demos, full.trials, full.test_seed, full.val_seed) == (100, 50, 30000, 40000)
    assert (full.dp.steps, full.dp.batch_size, full.dp.lr, full.dp.warmup_steps) == (8000, 64, 3e-4, 300)
    assert (full.act.steps, full.act.warmup_steps, full.gmr_components) == (2000, 100, 5)
    assert full.network_preset == "cpu" and preset("full", "cuda").network_preset == "paper"
    demo = preset("demo")
    demo.check()
    assert demo.tasks == ("box_lifting",) and "manidp" in demo.methods and "dp" in demo.methods
    assert BenchConfig.from_dict(demo.to_dict()) == demo


def test_overlapping_seeds_and_bad_settings_are_refused():
    with pytest.raises(InvalidInputError, match="overlap"):
        preset("demo").with_changes(val_seed=30010).check()
    with pytest.raises(InvalidInputError, match="methods"):
        preset("demo").with_changes(methods=("dp", "ppo")).check()
    with pytest.raises(InvalidInputError, match="unknown bench settings"):
        BenchConfig.from_dict({"trails": 5})


def test_stage_records(tmp_path):
    settings = {"task": "box_lifting", "n": 2}
    assert check_stage(tmp_path, "demos", settings) is None
    started = start_stage(tmp_path, "demos", settings)
    assert check_stage(tmp_path, "demos", settings) is None  # running, not finished: resume it
    with pytest.raises(ResumeError, match="n: 2 there, 3 now"):
        check_stage(tmp_path, "demos", {**settings, "n": 3})  # refused even before it has finished
    finish_stage(tmp_path, "demos", settings, {"episodes": 2}, started)
    assert check_stage(tmp_path, "demos", settings)["result"] == {"episodes": 2}
    with pytest.raises(ResumeError, match="profile"):
        check_stage(tmp_path, "profile", settings)


def test_cuda_without_a_gpu_is_one_line(capsys, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    rc, out, err = run(["--device", "cuda", "--out", tmp_path / "b"], capsys)
    assert rc == 2 and out == ""
    assert err.startswith("manidp bench: error: --device cuda") and len(err.strip().splitlines()) == 1
