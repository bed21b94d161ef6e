"""Typed configuration of the classical time-driven GMM-GMR policy (joint space, open loop)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from manidp.errors import InvalidInputError
from manidp.learning.vector_gmm import check_n_components

OBJECT_OFFSETS = ("none", "ik")


@dataclass
class GMRConfig:
    """GMM over [t, q] (t in seconds = control step / fps, q the commanded joint targets).

    n_components: K (default 5, the paper's), or None to pick K by BIC over `candidates` (on
    these tasks BIC keeps falling up to the largest K tried: see `fit_gmr_policy`). reg / max_iter / tol: EM's
    relative covariance regulariser, iteration cap and stopping tolerance (on the mean per-sample
    log-likelihood). horizon: steps returned by `predict_action_chunk`. gripper_indices: action
    entries clipped to [0, 1]. object_offset: "none" plays q(t) as regressed; "ik" shifts both
    end-effectors by the object's first-observation offset from the demonstrations' mean start
    position, through the IK of `robot`. cameras / image_size: GMR reads no images; they say so to
    the evaluation, which sets up observations from a policy's config.
    """

    n_components: int | None = 5
    candidates: tuple[int, ...] = tuple(range(1, 11))
    reg: float = 1e-4
    max_iter: int = 200
    tol: float = 1e-5
    fps: float = 10.0
    action_dim: int = 14
    gripper_indices: tuple[int, ...] = (6, 13)
    horizon: int = 16
    object_offset: str = "none"
    robot: str = "aloha"
    cameras: tuple[str, ...] = ()
    image_size: tuple[int, int] = (240, 320)

    def __post_init__(self) -> None:
        if self.n_components is not None:
            self.n_components = check_n_components(self.n_components)
        self.candidates = tuple(check_n_components(k) for k in self.candidates)
        if self.n_components is None and not self.candidates:
            raise InvalidInputError("candidates is empty: give n_components or numbers of components to try")
        if not self.fps > 0:
            raise InvalidInputError(f"fps must be > 0, got {self.fps}")
        if int(self.action_dim) < 1 or int(self.horizon) < 1:
            raise InvalidInputError(
                f"action_dim and horizon must be >= 1, got {self.action_dim} and {self.horizon}"
            )
        self.gripper_indices = tuple(int(i) for i in self.gripper_indices)
        bad = [i for i in self.gripper_indices if not 0 <= i < self.action_dim]
        if bad:
            raise InvalidInputError(f"gripper_indices {bad} lie outside the {self.action_dim} actions")
        if self.object_offset not in OBJECT_OFFSETS:
            raise InvalidInputError(
                f"object_offset must be one of {OBJECT_OFFSETS}, got {self.object_offset!r}"
            )
        if self.cameras:
            raise InvalidInputError(f"the GMR policy reads no cameras, got cameras={self.cameras}")
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("candidates", "gripper_indices", "cameras", "image_size"):
            d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GMRConfig:
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise InvalidInputError(f"unknown GMR config field(s) {sorted(unknown)}")
        d = dict(d)
        for key in ("candidates", "gripper_indices", "cameras", "image_size"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)
