"""Time-driven GMM/GMR over z = [t, y] for vectors y in R^m (Euclidean), with BIC model selection.

EM runs on the joint samples (t_n, y_n); GMR conditions the mixture on t and returns the mean of
y given t and its covariance (the law of total covariance over the components). `EuclideanGMM`
is this model applied to vech(X) of symmetric matrices; `manidp.policies.gmr` applies it to joint
trajectories. Initialisation is deterministic (K equal-count time bins), so a fit needs no seed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch

from manidp.errors import FileFormatError, InvalidInputError, ManidpError, ShapeError
from manidp.learning.gaussian import (
    check_loaded_model,
    check_model_format,
    check_query,
    check_vector_samples,
    fit_history,
    list_to_tensor,
    log_gaussian,
    require_fitted,
    restore_fit_history,
    tensor_to_list,
    time_bins,
    time_responsibilities,
)
from manidp.utils.io import read_json, write_json_atomic

STATE_KEYS = ("priors", "means", "covariances", "reg_diag")


def check_n_components(n_components: Any) -> int:
    if isinstance(n_components, bool) or int(n_components) != n_components or int(n_components) < 1:
        raise InvalidInputError(f"n_components must be an integer >= 1, got {n_components!r}")
    return int(n_components)


class VectorGMM:
    """Gaussian mixture over z = [t, y] (y (m,)) with EM and time-driven GMR.

    `reg` is relative: `reg * var(z_i)` (over the training samples) is added to each diagonal entry
    of every covariance, which keeps components of near-constant coordinates non-singular.
    """

    FORMAT = "manidp.VectorGMM"
    FORMAT_VERSION = 1

    def __init__(
        self, n_components: int = 5, *, reg: float = 1e-4, max_iter: int = 100, tol: float = 1e-4
    ) -> None:
        self.n_components = check_n_components(n_components)
        if not reg >= 0:
            raise InvalidInputError(f"reg must be >= 0, got {reg}")
        if int(max_iter) < 1:
            raise InvalidInputError(f"max_iter must be >= 1, got {max_iter}")
        self.reg = float(reg)
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.priors_: torch.Tensor | None = None  # (K,)
        self.means_: torch.Tensor | None = None  # (K, 1 + m): [mu_t, mu_y]
        self.covariances_: torch.Tensor | None = None  # (K, 1 + m, 1 + m)
        self.reg_diag_: torch.Tensor | None = None  # (1 + m,)
        self.n_iter_ = 0
        self.converged_ = False
        self.log_likelihood_history_: list[float] = []  # mean log-likelihood per sample, per iteration

    def get_config(self) -> dict[str, Any]:
        return {
            "n_components": self.n_components,
            "reg": self.reg,
            "max_iter": self.max_iter,
            "tol": self.tol,
        }

    # ------------------------------------------------------------ sizes
    @property
    def dim(self) -> int:
        """m, the size of y (subclasses report their own notion of dimension)."""
        require_fitted(self)
        return self.means_.shape[-1] - 1

    @staticmethod
    def _feature_size(dim: int) -> int:
        """Size of y for a model of dimension `dim` (identity here)."""
        return dim

    @property
    def time_means_(self) -> torch.Tensor:
        require_fitted(self)
        return self.means_[:, 0]

    @property
    def n_parameters(self) -> int:
        """Free parameters: K - 1 priors, K means and K full covariances of size D = 1 + m."""
        require_fitted(self)
        k, d = self.means_.shape
        return (k - 1) + k * d + k * d * (d + 1) // 2

    # ------------------------------------------------------------ EM
    def _log_joint(self, z: torch.Tensor) -> torch.Tensor:
        return torch.log(self.priors_) + log_gaussian(z[:, None] - self.means_[None], self.covariances_)

    def _m_step(self, z: torch.Tensor, h: torch.Tensor) -> None:
        nk = h.sum(0).clamp_min(1e-10)
        self.priors_ = nk / z.shape[0]
        self.means_ = h.mT @ z / nk[:, None]
        u = z[:, None] - self.means_[None]
        cov = torch.bmm((h[..., None] * u).permute(1, 2, 0), u.permute(1, 0, 2)) / nk[:, None, None]
        self.covariances_ = 0.5 * (cov + cov.mT) + torch.diag(self.reg_diag_)

    def _fit_z(self, z: torch.Tensor) -> VectorGMM:
        """EM on joint samples z (N, 1 + m) whose first column is time."""
        t = z[:, 0]
        if z.shape[0] < self.n_components:
            raise InvalidInputError(
                f"got {z.shape[0]} samples for {self.n_components} components; "
                "need at least one sample per component"
            )
        if float(t.max() - t.min()) <= 0.0:
            raise InvalidInputError("t must take more than one value (every sample has the same time stamp)")
        self.reg_diag_ = self.reg * z.var(0, unbiased=False).clamp_min(1e-12)
        h = torch.nn.functional.one_hot(time_bins(t, self.n_components), self.n_components).to(torch.float64)
        self._m_step(z, h)
        self.log_likelihood_history_ = []
        self.converged_ = False
        for it in range(1, self.max_iter + 1):
            logp = self._log_joint(z)
            self.log_likelihood_history_.append(float(torch.logsumexp(logp, -1).mean()))
            self.n_iter_ = it
            if it > 1 and abs(self.log_likelihood_history_[-1] - self.log_likelihood_history_[-2]) < self.tol:
                self.converged_ = True
                break
            self._m_step(z, torch.softmax(logp, -1))
        return self

    def _samples(self, t: Any, y: Any) -> torch.Tensor:
        """Validated joint samples z (N, 1 + m) from the user's inputs."""
        t, y = check_vector_samples(t, y)
        return torch.cat([t[:, None], y], -1)

    def fit(self, t: Any, Y: Any) -> VectorGMM:
        """Fit to times t (N,) and vectors Y (N, m); returns self."""
        return self._fit_z(self._samples(t, Y))

    # ------------------------------------------------------------ scores
    def score_samples(self, t: Any, Y: Any) -> torch.Tensor:
        """log p(t_n, y_n) per sample, (N,)."""
        require_fitted(self)
        z = self._samples(t, Y)
        if z.shape[-1] != self.means_.shape[-1]:
            raise ShapeError(
                f"the samples have {z.shape[-1] - 1} values besides time; "
                f"the model has {self.means_.shape[-1] - 1}"
            )
        return torch.logsumexp(self._log_joint(z), -1)

    def log_likelihood(self, t: Any, Y: Any) -> float:
        """Total log-likelihood of the samples."""
        return float(self.score_samples(t, Y).sum())

    def bic(self, t: Any, Y: Any) -> float:
        """Bayesian information criterion -2 log L + p log N (lower is better)."""
        scores = self.score_samples(t, Y)
        return float(-2.0 * scores.sum() + self.n_parameters * math.log(scores.shape[0]))

    # ------------------------------------------------------------ GMR
    def _regress_y(self, t_query: Any) -> tuple[torch.Tensor, torch.Tensor]:
        require_fitted(self)
        t = check_query(t_query)
        sig_tt = self.covariances_[:, 0, 0]
        sig_yt = self.covariances_[:, 1:, 0]
        h = time_responsibilities(t, self.priors_, self.means_[:, 0], sig_tt)
        dt = t[:, None] - self.means_[None, :, 0]
        mu = self.means_[None, :, 1:] + sig_yt[None] * (dt / sig_tt)[..., None]  # (M, K, m)
        mean = (h[..., None] * mu).sum(1)
        cond = self.covariances_[:, 1:, 1:] - sig_yt[:, :, None] * sig_yt[:, None, :] / sig_tt[:, None, None]
        second = cond[None] + mu[..., :, None] * mu[..., None, :]
        cov = (h[..., None, None] * second).sum(1) - mean[..., :, None] * mean[..., None, :]
        return mean, 0.5 * (cov + cov.mT)

    def regress(self, t_query: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """GMR: t (M,) -> (E[y | t] (M, m), Cov[y | t] (M, m, m))."""
        return self._regress_y(t_query)

    # ------------------------------------------------------------ persistence
    def state_tensors(self) -> dict[str, torch.Tensor]:
        """The fitted arrays (float64), e.g. for safetensors."""
        require_fitted(self)
        return {k: getattr(self, f"{k}_").detach().clone() for k in STATE_KEYS}

    def load_state_tensors(self, state: dict[str, Any], dim: int, source: str = "data") -> VectorGMM:
        """Set the fitted arrays from `state` (as written by `state_tensors`), checking their shapes."""
        k, size = self.n_components, 1 + self._feature_size(int(dim))
        shapes = {"priors": (k,), "means": (k, size), "covariances": (k, size, size), "reg_diag": (size,)}
        missing = [key for key in STATE_KEYS if key not in state]
        if missing:
            raise FileFormatError(f"{source} lacks the {type(self).__name__} field {missing[0]!r}")
        for key in STATE_KEYS:
            value = state[key]
            if isinstance(value, torch.Tensor):
                value = value.detach().cpu().to(torch.float64).tolist()
            setattr(self, f"{key}_", list_to_tensor(value, key, shapes[key]))
        return self

    def to_dict(self) -> dict[str, Any]:
        require_fitted(self)
        return {
            "format": self.FORMAT,
            "version": self.FORMAT_VERSION,
            "config": self.get_config(),
            "dim": self.dim,
            **{k: tensor_to_list(v) for k, v in self.state_tensors().items()},
            **fit_history(self),
        }

    def save(self, path: str | Path) -> Path:
        return write_json_atomic(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "data") -> VectorGMM:
        check_model_format(data, cls.FORMAT, cls.FORMAT_VERSION, source, f"a {cls.__name__}")
        try:
            model = cls(**data["config"])
            model.load_state_tensors(data, int(data["dim"]), source)
            restore_fit_history(model, data)
        except KeyError as err:
            raise FileFormatError(f"{source} lacks the {cls.__name__} field {err.args[0]!r}") from err
        except FileFormatError:
            raise
        except ManidpError as err:
            raise FileFormatError(f"{source}: {err}") from err
        except (TypeError, ValueError) as err:  # unknown config keys, values that are not numbers
            raise FileFormatError(f"{source} is not a valid {cls.__name__} file ({err})") from err
        check_loaded_model(model, source, cls.__name__)
        return model

    @classmethod
    def load(cls, path: str | Path) -> VectorGMM:
        """Read a model written by `save` (JSON only, nothing is unpickled)."""
        return cls.from_dict(read_json(path, cls.__name__), source=str(path))


def select_by_bic(
    t: Any, Y: Any, candidates: Iterable[int], **kwargs: Any
) -> tuple[VectorGMM, list[dict[str, Any]]]:
    """Fit one VectorGMM per K in `candidates` (kwargs: reg, max_iter, tol) and return the one of
    lowest BIC (the smallest K on ties) with the table [{n_components, bic, log_likelihood,
    n_parameters, n_iter, converged}] in the order of `candidates`."""
    ks = [check_n_components(k) for k in candidates]
    if not ks:
        raise InvalidInputError("candidates is empty; give at least one number of components")
    model = VectorGMM(ks[0], **kwargs)
    z = model._samples(t, Y)
    best, table = None, []
    for k in ks:
        fitted = VectorGMM(k, **kwargs)._fit_z(z)
        ll = float(torch.logsumexp(fitted._log_joint(z), -1).sum())
        bic = -2.0 * ll + fitted.n_parameters * math.log(z.shape[0])
        table.append(
            {
                "n_components": k,
                "bic": bic,
                "log_likelihood": ll,
                "n_parameters": fitted.n_parameters,
                "n_iter": fitted.n_iter_,
                "converged": fitted.converged_,
            }
        )
        if best is None or bic < best[0] or (bic == best[0] and k < best[1].n_components):
            best = (bic, fitted)
    return best[1], table
