"""Flat time-driven GMM/GMR over [t, vech(X)]: the paper's "GMM-GMR" baseline.

The matrices are treated as vectors in Euclidean space, so regressed "ellipsoids" are weighted
sums of linear regressions and may leave the SPD cone. `regress` returns them as they are; use
`manidp.spd.is_spd` to count the ones that left it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from manidp.errors import FileFormatError, InvalidInputError, ManidpError
from manidp.learning.gaussian import (
    check_fit_inputs,
    check_loaded_model,
    check_model_dim,
    check_model_format,
    check_query,
    check_samples,
    fit_history,
    list_to_tensor,
    log_gaussian,
    require_fitted,
    restore_fit_history,
    tensor_to_list,
    time_bins,
    time_responsibilities,
)
from manidp.spd.mandel import dim_from_size, unvech, vech
from manidp.utils.io import read_json, write_json_atomic

FORMAT = "manidp.EuclideanGMM"
FORMAT_VERSION = 1


class EuclideanGMM:
    """Gaussian mixture over z = [t, vech(X)] with EM and time-driven GMR, in flat space.

    Same interface as `SPDGMM`. `reg` is relative: `reg * var(z_i)` is added to each diagonal
    entry of every covariance. X only needs to be symmetric (it is not required to be SPD).
    """

    def __init__(
        self, n_components: int = 5, *, reg: float = 1e-4, max_iter: int = 100, tol: float = 1e-4
    ) -> None:
        if int(n_components) < 1:
            raise InvalidInputError(f"n_components must be >= 1, got {n_components}")
        if reg < 0:
            raise InvalidInputError(f"reg must be >= 0, got {reg}")
        self.n_components = int(n_components)
        self.reg = float(reg)
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.priors_: torch.Tensor | None = None
        self.means_: torch.Tensor | None = None  # (K, 1 + m): [mu_t, mu_vech]
        self.covariances_: torch.Tensor | None = None  # (K, 1 + m, 1 + m)
        self.reg_diag_: torch.Tensor | None = None
        self.n_iter_ = 0
        self.converged_ = False
        self.log_likelihood_history_: list[float] = []

    def get_config(self) -> dict[str, Any]:
        return {
            "n_components": self.n_components,
            "reg": self.reg,
            "max_iter": self.max_iter,
            "tol": self.tol,
        }

    @property
    def dim(self) -> int:
        require_fitted(self)
        return dim_from_size(self.means_.shape[-1] - 1, "model mean")

    @property
    def time_means_(self) -> torch.Tensor:
        require_fitted(self)
        return self.means_[:, 0]

    @staticmethod
    def _stack(t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([t[:, None], vech(x)], dim=-1)

    def _log_joint(self, z: torch.Tensor) -> torch.Tensor:
        return torch.log(self.priors_) + log_gaussian(z[:, None] - self.means_[None], self.covariances_)

    def _m_step(self, z: torch.Tensor, h: torch.Tensor) -> None:
        nk = h.sum(0).clamp_min(1e-10)
        self.priors_ = nk / z.shape[0]
        self.means_ = h.mT @ z / nk[:, None]
        u = z[:, None] - self.means_[None]
        cov = torch.einsum("nk,nki,nkj->kij", h, u, u) / nk[:, None, None]
        self.covariances_ = 0.5 * (cov + cov.mT) + torch.diag(self.reg_diag_)

    def fit(self, t: Any, X: Any) -> EuclideanGMM:
        """Fit to t (N,) and symmetric X (N, d, d); returns self. Initialised with K time bins."""
        t, x = check_fit_inputs(t, X, self.n_components, spd=False)
        z = self._stack(t, 0.5 * (x + x.mT))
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

    def log_likelihood(self, t: Any, X: Any) -> float:
        """Total log-likelihood of the samples (t (N,), X (N, d, d))."""
        require_fitted(self)
        t, x = check_samples(t, X, spd=False)
        check_model_dim(x, self.dim)
        return float(torch.logsumexp(self._log_joint(self._stack(t, x)), -1).sum())

    def regress(self, t_query: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat GMR: t (M,) -> (matrices (M, d, d), not necessarily SPD; covariances (M, m, m)).

        The covariances are in vech coordinates (`manidp.spd.vech`)."""
        require_fitted(self)
        t = check_query(t_query)
        sig_tt = self.covariances_[:, 0, 0]
        sig_xt = self.covariances_[:, 1:, 0]
        h = time_responsibilities(t, self.priors_, self.means_[:, 0], sig_tt)
        dt = t[:, None] - self.means_[None, :, 0]
        mu = self.means_[None, :, 1:] + sig_xt[None] * (dt / sig_tt)[..., None]  # (M, K, m)
        mean = (h[..., None] * mu).sum(1)
        cond = self.covariances_[:, 1:, 1:] - sig_xt[:, :, None] * sig_xt[:, None, :] / sig_tt[:, None, None]
        second = cond[None] + mu[..., :, None] * mu[..., None, :]
        cov = (h[..., None, None] * second).sum(1) - mean[..., :, None] * mean[..., None, :]
        return unvech(mean), 0.5 * (cov + cov.mT)

    def to_dict(self) -> dict[str, Any]:
        require_fitted(self)
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "config": self.get_config(),
            "dim": self.dim,
            "priors": tensor_to_list(self.priors_),
            "means": tensor_to_list(self.means_),
            "covariances": tensor_to_list(self.covariances_),
            "reg_diag": tensor_to_list(self.reg_diag_),
            **fit_history(self),
        }

    def save(self, path: str | Path) -> Path:
        return write_json_atomic(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "data") -> EuclideanGMM:
        check_model_format(data, FORMAT, FORMAT_VERSION, source, "a EuclideanGMM")
        try:
            model = cls(**data["config"])
            k, d = model.n_components, int(data["dim"])
            size = 1 + d * (d + 1) // 2
            model.priors_ = list_to_tensor(data["priors"], "priors", (k,))
            model.means_ = list_to_tensor(data["means"], "means", (k, size))
            model.covariances_ = list_to_tensor(data["covariances"], "covariances", (k, size, size))
            model.reg_diag_ = list_to_tensor(data["reg_diag"], "reg_diag", (size,))
            restore_fit_history(model, data)
        except KeyError as err:
            raise FileFormatError(f"{source} lacks the EuclideanGMM field {err.args[0]!r}") from err
        except ManidpError as err:
            raise FileFormatError(f"{source}: {err}") from err
        except (TypeError, ValueError) as err:  # unknown config keys, values that are not numbers
            raise FileFormatError(f"{source} is not a valid EuclideanGMM file ({err})") from err
        check_loaded_model(model, source, "EuclideanGMM")
        return model

    @classmethod
    def load(cls, path: str | Path) -> EuclideanGMM:
        """Read a model written by `save` (JSON only, nothing is unpickled)."""
        return cls.from_dict(read_json(path, "EuclideanGMM"), source=str(path))
