"""The classical time-driven GMM-GMR policy: q(t) = E[q | t] of a GMM over [t, q], played open loop.

Time is the control step since `reset()` times 1 / fps (0.1 s at 10 Hz), clamped to the time range
of the demonstrations (before their start and after their end the policy holds the end points).
Observations are read only with `object_offset="ik"`, and only the first one of an episode: the
object's position offset from the demonstrations' mean start position moves both end-effector
trajectories (FK of q(t), shifted, yaw turned toward the new position as the experts do, solved
back by damped least-squares IK).
Gripper entries are clipped to [0, 1].

Folder format (as the other policies): config.json {type, config, normalizers: {} (GMR works in
joint units; EM is affine-equivariant apart from its relative regulariser), fit} and
model.safetensors (the mixture's priors, means, covariances, reg_diag; float64).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from manidp.errors import FileFormatError, InvalidInputError, ShapeError
from manidp.learning.vector_gmm import STATE_KEYS, VectorGMM
from manidp.policies.diffusion.policy import CONFIG_FILE, WEIGHTS_FILE, read_policy_metadata
from manidp.policies.gmr.config import GMRConfig
from manidp.utils.io import atomic_path, write_json_atomic

POLICY_TYPE = "manidp.gmr"


class GMRPolicy:
    """GMR over a fitted `VectorGMM` of [t, q] (q: the action layout, (action_dim,)).

    time_range: (t_first, t_last) of the demonstrations [s]; object_reference: their mean first
    object position (3,) [m] (needed for object_offset "ik"); fit_info: what the fit recorded.
    """

    name = "gmr"
    policy_type = POLICY_TYPE

    def __init__(
        self,
        config: GMRConfig,
        gmm: VectorGMM,
        time_range: tuple[float, float],
        object_reference: np.ndarray | None = None,
        fit_info: dict[str, Any] | None = None,
    ) -> None:
        if gmm.dim != config.action_dim:
            raise ShapeError(
                f"the GMM is over {gmm.dim} values besides time; the config has {config.action_dim}"
            )
        if not time_range[0] <= time_range[1]:
            raise InvalidInputError(f"time_range must be (first, last) with first <= last, got {time_range}")
        if config.object_offset == "ik" and object_reference is None:
            raise InvalidInputError("object_offset 'ik' needs the demonstrations' object_reference (3,)")
        self.config, self.gmm = config, gmm
        self.time_range = (float(time_range[0]), float(time_range[1]))
        self.object_reference = None if object_reference is None else np.asarray(object_reference, float)
        self.fit_info = dict(fit_info or {})
        self.profile = None  # a BME profile (SPDGMM) for the evaluation's metrics, when attached
        self._arm = None
        self.reset()

    # ------------------------------------------------------------ the trajectory
    def times(self, steps: Any) -> torch.Tensor:
        """Control steps (M,) -> GMR query times (M,) [s], clamped to the demonstrations' range."""
        t = torch.as_tensor(np.asarray(steps, dtype=np.float64)).reshape(-1) / self.config.fps
        return t.clamp(*self.time_range)

    def trajectory(self, steps: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """GMR at control steps (M,): joint targets E[q | t] (M, action_dim) and Cov[q | t]
        (M, action_dim, action_dim), before any object offset or gripper clipping."""
        return self.gmm.regress(self.times(steps))

    def _robot(self):
        if self._arm is None:
            from manidp.robot.dual_arm import DualArm

            self._arm = DualArm.named(self.config.robot)
        return self._arm

    def shift_end_effectors(self, q: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
        """Joint targets (M, 14) whose end-effectors are moved by `offset` (M, 3) or (3,) [m, world],
        as the experts place a hand: each gripper's yaw follows the azimuth of its new position seen
        from the arm's first joint, its pitch and roll are kept; solved by damped least-squares IK
        started from q (joint changes of about 0.1 rad for 2 cm). Keeping the whole orientation
        instead flips the wrist rotation by about pi / 2 where the wrist angle crosses zero (a wrist
        singularity these trajectories pass); position-only IK tilts the pads by up to 5 degrees."""
        from manidp.robot.ik import solve_ik

        arm = self._robot()
        n = arm.n_arm_joints
        if q.shape[-1] != 2 * n + 2:
            raise ShapeError(
                f"object_offset 'ik' needs the {2 * n + 2}-value dual-arm layout, got {q.shape[-1]}"
            )
        offset = torch.as_tensor(offset, dtype=torch.float64).expand(q.shape[0], 3)
        out = q.clone()
        for side, pose in enumerate(arm.fk(q)):
            base = (arm.chain.base[side] @ arm.chain.fixed[side, 0])[:3, 3]
            before = pose[:, :3, 3] - base
            after = before + offset
            turn = torch.atan2(after[:, 1], after[:, 0]) - torch.atan2(before[:, 1], before[:, 0])
            c, s = torch.cos(turn), torch.sin(turn)
            rz = torch.zeros(q.shape[0], 3, 3, dtype=torch.float64)
            rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
            cols = slice(side * (n + 1), side * (n + 1) + n)
            out[:, cols], _ = solve_ik(arm, side, pose[:, :3, 3] + offset, rz @ pose[:, :3, :3], q[:, cols])
        return out

    def actions(self, steps: Any, offset: Any | None = None) -> np.ndarray:
        """The actions (M, action_dim) played at control steps (M,): GMR mean, shifted by the object
        `offset` (3,) or (M, 3) through IK when given, grippers clipped to [0, 1]."""
        q, _ = self.trajectory(steps)
        if offset is not None:
            q = self.shift_end_effectors(q, torch.as_tensor(np.asarray(offset, dtype=np.float64)))
        grip = list(self.config.gripper_indices)
        q[:, grip] = q[:, grip].clamp(0.0, 1.0)
        return q.numpy()

    def object_offset(self, object_state: Any) -> np.ndarray | None:
        """Offset (3,) [m] of an observed object position from the demonstrations' mean start
        (None unless object_offset is "ik")."""
        if self.config.object_offset != "ik":
            return None
        state = np.asarray(object_state, dtype=np.float64).reshape(-1)
        if state.shape[0] < 3 or not np.isfinite(state[:3]).all():
            raise InvalidInputError(
                f"object_offset 'ik' needs a finite object position (the first 3 values of object_state), "
                f"got {state.tolist()}"
            )
        return state[:3] - self.object_reference

    # ------------------------------------------------------------ closed-loop API
    def reset(self) -> None:
        """Restart time at 0 and forget the episode's object offset (call at every episode start)."""
        self._step = 0
        self._offset: np.ndarray | None = None
        self._plan: np.ndarray | None = None  # (steps, action_dim), from the episode's first step

    def _episode_offset(self, obs: dict[str, Any] | None) -> np.ndarray | None:
        if self.config.object_offset != "ik":
            return None
        if self._offset is None:
            if obs is None or "object_state" not in obs:
                raise InvalidInputError("object_offset 'ik' needs an observation with object_state")
            self._offset = self.object_offset(obs["object_state"])
        return self._offset

    def select_action(
        self, obs: dict[str, Any] | None = None, generator: torch.Generator | None = None
    ) -> np.ndarray:
        """The action (action_dim,) of the current control step; advances time by one step.
        `generator` is unused (GMR is deterministic). The episode's whole trajectory is computed at
        its first step (one batched IK with object_offset "ik"); past the demonstrations' last time
        the last target is held."""
        if self._plan is None:
            last = round(self.time_range[1] * self.config.fps)
            self._plan = self.actions(np.arange(last + 1), self._episode_offset(obs))
        action = self._plan[min(self._step, len(self._plan) - 1)]
        self._step += 1
        return action.astype(np.float64)

    def predict_action_chunk(
        self,
        obs: dict[str, Any] | None = None,
        generator: torch.Generator | None = None,
        episode_step: int | None = None,
    ) -> torch.Tensor:
        """The next `horizon` actions of the time-driven trajectory from `episode_step` (default: the
        current step), (B, horizon, action_dim) float32. `obs` is the environment's observation or a
        batch of the training windows' layout (obs/object_state (B, n_obs, k), which gives B); its
        object state is read only with object_offset "ik", and only when this episode has no
        offset yet (select_action stores the first observation's)."""
        start = self._step if episode_step is None else int(episode_step)
        steps = np.arange(start, start + self.config.horizon)
        batch = obs is not None and any(str(k).startswith("obs/") for k in obs)
        size = 1
        if batch:
            first = next(v for k, v in obs.items() if str(k).startswith("obs/"))
            size = int(first.shape[0])
        if self.config.object_offset != "ik":
            chunk = np.broadcast_to(self.actions(steps), (size, *steps.shape, self.config.action_dim))
        elif self._offset is not None or not batch:
            chunk = self.actions(steps, self._episode_offset(obs))[None].repeat(size, 0)
        else:
            if "obs/object_state" not in obs:
                raise InvalidInputError("object_offset 'ik' needs obs/object_state in the batch")
            states = np.asarray(torch.as_tensor(obs["obs/object_state"]).double())[:, 0]
            chunk = np.stack([self.actions(steps, self.object_offset(s)) for s in states])
        return torch.tensor(np.array(chunk), dtype=torch.float32)

    def compute_loss(self, batch: dict[str, Any]) -> torch.Tensor:
        """Negative mean log-likelihood of a batch's (time, action) pairs under the GMM (a scalar):
        batch["time"] (B,) or (B, H) in seconds and batch["action"] (B, action_dim) or
        (B, H, action_dim). (`EpisodeWindows` batches carry no time; add it from the step index.)"""
        if "time" not in batch or "action" not in batch:
            raise InvalidInputError(
                "compute_loss needs batch['time'] (B,) or (B, H) [s] and batch['action'] (..., "
                f"{self.config.action_dim}); got keys {sorted(batch)}"
            )
        t = torch.as_tensor(batch["time"], dtype=torch.float64)
        a = torch.as_tensor(batch["action"], dtype=torch.float64)
        if a.shape[:-1] != t.shape:
            raise ShapeError(
                f"batch['action'] {tuple(a.shape)} must be batch['time'] {tuple(t.shape)} plus one axis"
            )
        return -self.gmm.score_samples(t.reshape(-1), a.reshape(-1, a.shape[-1])).mean()

    # ------------------------------------------------------------ persistence
    def _metadata(self) -> dict[str, Any]:
        return {
            "type": self.policy_type,
            "config": self.config.to_dict(),
            "normalizers": {},
            "fit": {
                **self.fit_info,
                "n_components": self.gmm.n_components,
                "time_range": list(self.time_range),
                "object_reference": None if self.object_reference is None else self.object_reference.tolist(),
                "gmm_config": self.gmm.get_config(),
                "n_iter": self.gmm.n_iter_,
                "converged": self.gmm.converged_,
            },
        }

    def save_pretrained(self, folder: str | Path) -> Path:
        """config.json (type, config, fit record) + model.safetensors (the mixture); atomic writes."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(folder / WEIGHTS_FILE) as tmp:
            save_file({k: v.contiguous() for k, v in self.gmm.state_tensors().items()}, str(tmp))
        write_json_atomic(folder / CONFIG_FILE, self._metadata())
        return folder

    @classmethod
    def from_pretrained(cls, folder: str | Path) -> GMRPolicy:
        folder = Path(folder)
        meta = read_policy_metadata(folder, expected=cls.policy_type)
        try:
            config = GMRConfig.from_dict(meta["config"])
            fit = dict(meta["fit"])
            state = load_file(str(folder / WEIGHTS_FILE))
            if "priors" not in state:
                raise FileFormatError(f"{folder / WEIGHTS_FILE} lacks the tensor 'priors'")
            gmm_config = {k: v for k, v in fit.pop("gmm_config").items() if k != "n_components"}
            gmm = VectorGMM(int(state["priors"].shape[0]), **gmm_config)
            gmm.load_state_tensors(
                {k: state[k] for k in STATE_KEYS if k in state}, config.action_dim, str(folder)
            )
            gmm.n_iter_, gmm.converged_ = int(fit.pop("n_iter")), bool(fit.pop("converged"))
            time_range = tuple(fit.pop("time_range"))
            reference = fit.pop("object_reference")
        except (KeyError, TypeError) as err:
            raise FileFormatError(
                f"{folder / CONFIG_FILE} is not a GMR policy record ({err!r} missing or bad)"
            ) from err
        fit.pop("n_components", None)
        return cls(config, gmm, time_range, None if reference is None else np.asarray(reference), fit)
