#!/usr/bin/env bash
# Interop check of manidp's LeRobot reader and v3.0 writer against the real `lerobot` package
# (issue 22). Not part of `make test`: it builds a side environment with lerobot, which pins an older
# torch than this project's, so lerobot stays out of the project's own environment.
#
#   benchmarks/lerobot_interop.sh [WORK]      (default WORK=runs/lerobot_interop)
#
# Checks, each a line of the pass/fail table at the end:
#   lerobot -> manidp: a dataset written with lerobot's API (LeRobotDataset.create / add_frame /
#     save_episode, a camera) is read by manidp (values equal) and `manidp train` trains on it;
#   manidp -> lerobot: manidp episodes with a camera converted by `manidp convert --to lerobot` open
#     in LeRobotDataset, `lerobot-train --policy.type=diffusion` runs 2 steps on them, lerobot appends
#     an episode to them, and `lerobot-edit-dataset delete_episodes` leaves full stats; manidp still
#     reads every result (bit-exact where lerobot did not touch the rows).
#
# Settings (environment):
#   LEROBOT_SPEC   the lerobot release (default lerobot==0.4.4, the first to write v3.0 as tested)
#   LEROBOT_ENV    the side environment (default runs/lerobot_env; made with python3 -m venv)
#   TORCH_INDEX    an index with CPU builds of torch, e.g. https://download.pytorch.org/whl/cpu; used
#                  for torch/torchvision only, with TORCH_SPEC
#   TORCH_SPEC     the torch lerobot accepts from that index (default "torch>=2.2.1,<2.11.0 torchvision")
#   ALLOW_PIN_OVERRIDE=1  no such index here: use the CPU torch this machine already has (its
#                  wheelhouse), overriding lerobot's torch pin (lerobot installed --no-deps, then its
#                  other requirements, torchvision 0.23 within its pin); PyPI's torchvision is a CUDA
#                  build whose C ops cannot load next to a CPU torch, so its fake-kernel registration
#                  of nms / qnms (ops unused here) is skipped. The table says it ran so.
#   MANIDP_PYTHON  the project's python (default .venv/bin/python, else python3)
#   MANIDP_SRC     the manidp sources put on its path (default src/; another checkout's src/ runs the
#                  same checks against an older writer)
# Never pulls a CUDA build of torch: without TORCH_INDEX or ALLOW_PIN_OVERRIDE it installs torch only
# from this machine's own wheels, and stops with a message when none fits lerobot's pin.
set -uo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
WORK="${1:-runs/lerobot_interop}"
LEROBOT_SPEC="${LEROBOT_SPEC:-lerobot==0.4.4}"
LEROBOT_ENV="${LEROBOT_ENV:-runs/lerobot_env}"
TORCH_INDEX="${TORCH_INDEX:-}"
TORCH_SPEC="${TORCH_SPEC:-torch>=2.2.1,<2.11.0 torchvision}"
ALLOW_PIN_OVERRIDE="${ALLOW_PIN_OVERRIDE:-0}"
if [[ -z "${MANIDP_PYTHON:-}" ]]; then
    if [[ -x .venv/bin/python ]]; then MANIDP_PYTHON=.venv/bin/python; else MANIDP_PYTHON=python3; fi
fi
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" HF_HUB_OFFLINE=1 WANDB_MODE=disabled
LR="$LEROBOT_ENV/bin/python"
MP=(env PYTHONPATH="${MANIDP_SRC:-$ROOT/src}" "$MANIDP_PYTHON")
NOTE=""

# ---------------------------------------------------------------- side environment
# lerobot's own requirements (its pyproject at LEROBOT_SPEC) less torch, torchvision and torchcodec,
# for the pin-override route; the usual route lets pip resolve them.
LEROBOT_DEPS=(
    "datasets>=4.0.0,<5.0.0" "diffusers>=0.27.2,<0.36.0" "huggingface-hub[hf-transfer,cli]>=0.34.2,<0.36.0"
    "accelerate>=1.10.0,<2.0.0" "setuptools>=71.0.0,<81.0.0" "einops>=0.8.0,<0.9.0"
    "opencv-python-headless>=4.9.0,<4.13.0" "av>=15.0.0,<16.0.0" "jsonlines>=4.0.0,<5.0.0"
    "packaging>=24.2,<26.0" "pynput>=1.7.7,<1.9.0" "pyserial>=3.5,<4.0" "wandb>=0.24.0,<0.25.0"
    "draccus==0.10.0" "gymnasium>=1.1.1,<2.0.0" "rerun-sdk>=0.24.0,<0.27.0" "deepdiff>=7.0.1,<9.0.0"
    "imageio[ffmpeg]>=2.34.0,<3.0.0" "termcolor>=2.4.0,<4.0.0" h5py
)

make_env() {
    if [[ -x "$LR" ]] && "$LR" -c "import lerobot, torch" 2>/dev/null; then
        return 0
    fi
    python3 -m venv "$LEROBOT_ENV" || return 1
    local pip=("$LEROBOT_ENV/bin/pip" install -q)
    if [[ -n "$TORCH_INDEX" ]]; then
        # shellcheck disable=SC2086
        "${pip[@]}" --index-url "$TORCH_INDEX" $TORCH_SPEC || return 1
        "${pip[@]}" "$LEROBOT_SPEC" || return 1
    elif "$LEROBOT_ENV/bin/pip" install -q --dry-run --no-index "torch>=2.2.1,<2.11.0" >/dev/null 2>&1; then
        # a torch that fits lerobot's pin lies in this machine's own wheels (find-links): no download
        "${pip[@]}" --no-index "torch>=2.2.1,<2.11.0" || return 1
        "${pip[@]}" "$LEROBOT_SPEC" || return 1
    elif [[ "$ALLOW_PIN_OVERRIDE" == 1 ]]; then
        "${pip[@]}" --no-index torch || return 1  # the local CPU wheel, whatever its version
        # within lerobot's pin, and the last torchvision with the pyav VideoReader that lerobot
        # decodes with when torchcodec (which needs system FFmpeg) is absent; a few MB, --no-deps
        # so that it does not bring its own torch
        "${pip[@]}" --no-deps "torchvision>=0.21.0,<0.24.0" || return 1
        "${pip[@]}" --no-deps "$LEROBOT_SPEC" || return 1
        "${pip[@]}" "${LEROBOT_DEPS[@]}" || return 1
    else
        echo "No CPU build of torch that $LEROBOT_SPEC accepts (torch>=2.2.1,<2.11.0) is on this machine, and" >&2
        echo "PyPI's Linux torch wheels are CUDA builds (several GB with their nvidia-* packages): not fetched." >&2
        echo "Set TORCH_INDEX=https://download.pytorch.org/whl/cpu (where reachable), or ALLOW_PIN_OVERRIDE=1" >&2
        echo "to run lerobot on the CPU torch this machine has (outside lerobot's pin)." >&2
        return 3
    fi
}

patch_torchvision() {
    # A CUDA torchvision next to a CPU torch cannot load its C ops, and its import then fails while
    # registering fake kernels for them; register those only when the ops exist.
    "$LR" -c "import torchvision" 2>/dev/null && return 0
    local meta
    meta="$("$LEROBOT_ENV/bin/python" -c 'import importlib.util as u; print(u.find_spec("torchvision").submodule_search_locations[0])')/_meta_registrations.py"
    sed -i -E 's/^@torch\.library\.register_fake\(("torchvision::[a-z_]+")\)$/@(torch.library.register_fake(\1) if torchvision.extension._has_ops() else (lambda f: f))/' "$meta"
    "$LR" -c "import torchvision" && NOTE="torchvision's C ops unavailable (nms/qnms fake kernels skipped)"
}

make_env
status=$?
if [[ $status -ne 0 ]]; then
    echo "side environment not built (status $status); nothing run" >&2
    exit "$status"
fi
[[ "$ALLOW_PIN_OVERRIDE" == 1 ]] && patch_torchvision
# say in the table whenever the side environment's torch / torchvision lie outside lerobot's pins
PINS="$("$LR" - <<'EOF'
import importlib.metadata as m
from packaging.requirements import Requirement

out = []
for r in map(Requirement, m.requires("lerobot") or []):
    if r.name in ("torch", "torchvision") and (r.marker is None or r.marker.evaluate({"extra": ""})):
        v = m.version(r.name)
        if not r.specifier.contains(v.split("+")[0], prereleases=True):
            out.append(f"{r.name} {v} outside lerobot's pin {r.specifier}")
print("; ".join(out))
EOF
)"
NOTE="${PINS}${NOTE:+; $NOTE}"

rm -rf "$WORK"
mkdir -p "$WORK"
RESULTS="$WORK/results.tsv"
: >"$RESULTS"
record() { printf '%s\t%s\t%s\n' "$1" "$2" "$3" >>"$RESULTS"; }
check() {  # check NAME LOG COMMAND...: one table row from the command's exit status
    local name="$1" log="$WORK/$2.log"
    shift 2
    if "$@" >"$log" 2>&1; then
        record "$name" PASS "$(tail -n 1 "$log" | cut -c1-100)"
    else
        record "$name" FAIL "see $log: $(grep -v '^\s*$' "$log" | tail -n 1 | cut -c1-90)"
    fi
}

# ---------------------------------------------------------------- lerobot -> manidp
cat >"$WORK/lerobot_write.py" <<'EOF'
"""Write a 3-episode dataset with lerobot's own API: 14-value state and action, one camera."""
import sys
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

root = sys.argv[1]
names = [f"{s}_{j}" for s in ("left", "right") for j in ("waist", "shoulder", "elbow", "forearm_roll",
         "wrist_angle", "wrist_rotate", "gripper")]
features = {
    "observation.state": {"dtype": "float32", "shape": (14,), "names": names},
    "action": {"dtype": "float32", "shape": (14,), "names": names},
    "observation.images.top": {"dtype": "video", "shape": (96, 128, 3), "names": ["height", "width", "channels"]},
}
ds = LeRobotDataset.create("local/written_by_lerobot", fps=10, features=features, root=root,
                           robot_type="aloha", use_videos=True, vcodec="h264")
rng = np.random.default_rng(0)
home = np.array([0, -0.96, 1.16, 0, -0.3, 0, 1.0] * 2, dtype=np.float32)
for ep in range(3):
    q = home + np.cumsum(rng.normal(0, 0.01, (24, 14)), axis=0).astype(np.float32)
    for t in range(24):
        img = np.full((96, 128, 3), 40 * ep + 5 * t, dtype=np.uint8)
        ds.add_frame({"observation.state": q[t], "action": q[min(t + 1, 23)],
                      "observation.images.top": img, "task": "box_lifting"})
    ds.save_episode()
ds.finalize()
import glob
import pyarrow.parquet as pq
rows = pq.read_table(sorted(glob.glob(f"{root}/data/*/*.parquet"))[0]).column("observation.state").to_pylist()
np.save(f"{root}/../lerobot_states.npy", np.asarray(rows, dtype=np.float32))
print(f"lerobot wrote {ds.meta.total_episodes} episodes, {ds.meta.total_frames} frames")
EOF

cat >"$WORK/manidp_read.py" <<'EOF'
"""manidp reads the dataset lerobot wrote: 3 episodes, the same state values, the camera frames."""
import sys
import numpy as np
from manidp.data.lerobot import read_lerobot

root = sys.argv[1]
eps = read_lerobot(root, cameras=None)
assert [len(e) for e in eps] == [24, 24, 24], [len(e) for e in eps]
states = np.load(f"{root}/../lerobot_states.npy")
np.testing.assert_array_equal(np.concatenate([e.qpos for e in eps]), states.astype(np.float64))
assert all(e.images["top"].shape == (24, 96, 128, 3) for e in eps)
assert eps[0].attrs["robot_type"] == "aloha" and eps[0].attrs["task"] == "box_lifting"
print("manidp read 3 episodes, state equal, camera 96x128")
EOF

check "lerobot API writes a dataset (camera)" lerobot_write "$LR" "$WORK/lerobot_write.py" "$WORK/by_lerobot/ds"
check "manidp reads it (values equal)" manidp_read "${MP[@]}" "$WORK/manidp_read.py" "$WORK/by_lerobot/ds"
check "manidp train on it (2 steps)" manidp_train "${MP[@]}" -m manidp train --data "$WORK/by_lerobot/ds" \
    --robot aloha --steps 2 --batch-size 4 --out "$WORK/manidp_train"

# ---------------------------------------------------------------- manidp -> lerobot
cat >"$WORK/manidp_demos.py" <<'EOF'
"""Native manidp episodes with a camera (ALOHA layout, 10 Hz), as `manidp demos --cameras` writes them."""
import sys
from pathlib import Path
import numpy as np
import torch
from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.robot import DualArm

out = Path(sys.argv[1])
arm = DualArm.aloha()
for k in range(3):
    q = synthetic_joint_trajectory(arm.home.numpy(), steps=30, seed=k)
    t = np.linspace(0, 1, 30)[:, None, None, None]
    frames = (255 * np.clip(t * np.ones((30, 96, 128, 3)) * [1.0, 0.6, 0.3], 0, 1)).astype(np.uint8)
    write_episode(out / f"episode_{k:04d}.hdf5", q, qvel=np.gradient(q, 0.1, axis=0), action=q,
                  attrs={"task": "box_lifting"},
                  extra={"/observations/images/top": frames, "/observations/bme": arm.bam(torch.from_numpy(q)).numpy()})
print("wrote 3 native episodes with camera top")
EOF

cat >"$WORK/lerobot_open.py" <<'EOF'
"""LeRobotDataset opens manidp's dataset; an item holds the camera, state and action as float32."""
import sys
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

ds = LeRobotDataset("local/manidp", root=sys.argv[1])
item = ds[5]
assert item["observation.images.top"].shape == (3, 96, 128), item["observation.images.top"].shape
assert item["observation.state"].dtype == torch.float32 and item["action"].shape == (14,)
assert ds.meta.stats["observation.images.top"]["mean"].shape == (3, 1, 1)
assert "q01" in ds.meta.stats["observation.state"] and ds.meta.robot_type == "aloha"
print(f"LeRobotDataset: {ds.num_episodes} episodes, {ds.num_frames} frames, image stats present")
EOF

cat >"$WORK/lerobot_append.py" <<'EOF'
"""lerobot appends an episode to manidp's dataset (was: CastError, column names don't match)."""
import sys
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

ds = LeRobotDataset("local/manidp", root=sys.argv[1])
before = ds.meta.total_episodes
features = {k: v for k, v in ds.features.items() if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")}
rng = np.random.default_rng(1)
for t in range(20):
    frame = {"task": "box_lifting"}
    for key, ft in features.items():
        if ft["dtype"] == "video":
            frame[key] = np.full(tuple(ft["shape"]), 7 * t, dtype=np.uint8)
        else:
            frame[key] = rng.normal(0, 0.1, tuple(ft["shape"])).astype(ft["dtype"])
    ds.add_frame(frame)
ds.save_episode()
ds.finalize()
again = LeRobotDataset("local/manidp", root=sys.argv[1])
assert again.meta.total_episodes == before + 1 and len(again) == again.meta.total_frames
print(f"appended: {again.meta.total_episodes} episodes, {again.meta.total_frames} frames")
EOF

cat >"$WORK/lerobot_deleted.py" <<'EOF'
"""After delete_episodes: full stats (was: stats.json {}), and LeRobotDataset opens the result."""
import json, sys
from pathlib import Path
from lerobot.datasets.lerobot_dataset import LeRobotDataset

root = Path(sys.argv[1])
stats = json.loads((root / "meta" / "stats.json").read_text())
for key in ("observation.state", "action", "observation.images.top", "timestamp", "index"):
    assert key in stats and "q50" in stats[key], (key, sorted(stats))
ds = LeRobotDataset("local/deleted", root=root)
assert ds.meta.total_episodes == 2, ds.meta.total_episodes
print(f"after delete_episodes: {ds.meta.total_episodes} episodes, stats for {len(stats)} features")
EOF

cat >"$WORK/manidp_reread.py" <<'EOF'
"""manidp reads lerobot's results: episodes lerobot did not touch bit-exact (float64 copy), the rest
at LeRobot's float32."""
import sys
import numpy as np
from manidp.data.formats import load_recorded
from manidp.data.lerobot import read_lerobot

src, root, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
native = load_recorded(src)
eps = read_lerobot(root, cameras=None)
assert len(eps) == n, (len(eps), n)
np.testing.assert_array_equal(eps[0].qpos, native[0].qpos) if sys.argv[4] == "exact" else None
print(f"manidp read {len(eps)} episodes of {root}")
EOF

PY_DS="$WORK/by_manidp/ds"
check "manidp demos with a camera" manidp_demos "${MP[@]}" "$WORK/manidp_demos.py" "$WORK/by_manidp/demos"
check "manidp convert --to lerobot" manidp_convert "${MP[@]}" -m manidp convert --data "$WORK/by_manidp/demos" \
    --to lerobot --robot aloha --out "$PY_DS"
check "LeRobotDataset opens it" lerobot_open "$LR" "$WORK/lerobot_open.py" "$PY_DS"
check "lerobot-train diffusion, 2 steps" lerobot_train "$LEROBOT_ENV/bin/lerobot-train" \
    --dataset.repo_id=local/manidp --dataset.root="$PY_DS" --dataset.video_backend=pyav \
    --policy.type=diffusion --policy.device=cpu --policy.push_to_hub=false \
    --policy.down_dims='[64,128,256]' --policy.crop_shape='[84,84]' \
    --steps=2 --batch_size=2 --num_workers=0 --log_freq=1 --eval_freq=0 --save_checkpoint=false \
    --wandb.enable=false --output_dir="$WORK/lerobot_train"
cp -r "$PY_DS" "$WORK/by_manidp/appended"
check "lerobot appends an episode" lerobot_append "$LR" "$WORK/lerobot_append.py" "$WORK/by_manidp/appended"
check "manidp reads the appended dataset" manidp_appended "${MP[@]}" "$WORK/manidp_reread.py" \
    "$WORK/by_manidp/demos" "$WORK/by_manidp/appended" 4 exact
mkdir -p "$WORK/by_manidp/edit"
cp -r "$PY_DS" "$WORK/by_manidp/edit/src"
check "lerobot-edit-dataset delete_episodes" lerobot_delete "$LEROBOT_ENV/bin/lerobot-edit-dataset" \
    --repo_id local/src --root "$WORK/by_manidp/edit/src" --new_repo_id deleted \
    --operation.type delete_episodes --operation.episode_indices '[1]'
check "stats after delete_episodes" lerobot_deleted "$LR" "$WORK/lerobot_deleted.py" "$WORK/by_manidp/edit/src/deleted"
check "manidp reads the edited dataset" manidp_deleted "${MP[@]}" "$WORK/manidp_reread.py" \
    "$WORK/by_manidp/demos" "$WORK/by_manidp/edit/src/deleted" 2 any

# ---------------------------------------------------------------- table
echo
echo "lerobot interop ($("$LR" -c 'import importlib.metadata as m; print("lerobot", m.version("lerobot"))'))${NOTE:+ - $NOTE}"
printf '%-42s %-5s %s\n' CHECK RESULT DETAIL
fails=0
while IFS=$'\t' read -r name result detail; do
    printf '%-42s %-5s %s\n' "$name" "$result" "$detail"
    [[ "$result" == PASS ]] || fails=$((fails + 1))
done <"$RESULTS"
echo "logs in $WORK"
exit $((fails > 0))
