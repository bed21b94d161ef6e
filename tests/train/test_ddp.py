"""DDP over gloo on CPU: `accelerate launch` with 2 processes runs the same `manidp train`."""

import json
import os
import subprocess
import sys

from tests.train.test_trainer import data  # noqa: F401 (fixture)


def test_two_process_ddp_keeps_the_ranks_weights_identical(data, tmp_path):  # noqa: F811
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "accelerate.commands.launch", "--multi_gpu", "--num_processes", "2"]
    cmd += ["--num_machines", "1", "--mixed_precision", "no", "--dynamo_backend", "no", "-m", "manidp"]
    cmd += ["train", "--data", str(data), "--out", str(out), "--steps", "6", "--batch-size", "8"]
    cmd += ["--down-dims", "16,32", "--warmup-steps", "2", "--checkpoint-every", "3", "--log-every", "3"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "on 2 process(es)" in run.stdout
    report = json.loads((out / "ddp.json").read_text())
    assert report["world_size"] == 2
    sums = report["weights_checksum_per_rank"]
    assert len(sums) == 2 and sums[0] == sums[1] and report["identical"]
    assert (out / "policy" / "model.safetensors").exists()
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [3, 6]  # written once, by the main process
