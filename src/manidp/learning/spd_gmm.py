"""SPD-GMM fitted by EM and time-driven SPD-GMR (Jaquier et al., IJRR 40(2-3), 2021).

Each data point is (t, X): time as a Euclidean input, X a d x d SPD matrix. Component k has a
prior pi_k, a time mean mu_t,k, an SPD mean M_k and a covariance Sigma_k of size (1+m, 1+m),
m = d(d+1)/2, over u = [t - mu_t,k ; mandel(Log_{M_k} X)] in the tangent space at M_k.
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
from manidp.spd.checks import check_spd
from manidp.spd.mandel import congruence_matrix, mandel, unmandel
from manidp.spd.mean import mean as karcher_mean
from manidp.spd.riemann import exp_map, log_map, transport_operator
from manidp.utils.io import read_json, write_json_atomic

FORMAT = "manidp.SPDGMM"
FORMAT_VERSION = 1


class SPDGMM:
    """Gaussian mixture over (time, SPD matrix) with Riemannian EM and time-driven GMR.

    Args:
        n_components: K, the number of Gaussians (the paper uses 5).
        reg: covariance regularisation, relative to the data's spread: `reg * diag(var(t),
            s_X, ..., s_X)` is added to every covariance, with s_X the mean squared tangent norm
            (per coordinate) of the data around their Karcher mean. This keeps it independent
            of time and ellipsoid units (the reference's absolute 1e-4 is not).
        max_iter: EM iteration cap.
        tol: EM stops when the mean log-likelihood per sample changes by less than this.
        mean_iters: Gauss-Newton iterations for each component mean in the M-step.
        gmr_iters: fixed-point iterations of GMR (converges in about 5).
    """

    def __init__(
        self,
        n_components: int = 5,
        *,
        reg: float = 1e-4,
        max_iter: int = 100,
        tol: float = 1e-4,
        mean_iters: int = 10,
        gmr_iters: int = 20,
    ) -> None:
        if int(n_components) < 1:
            raise InvalidInputError(f"n_components must be >= 1, got {n_components}")
        if reg < 0:
            raise InvalidInputError(f"reg must be >= 0, got {reg}")
        self.n_components = int(n_components)
        self.reg = float(reg)
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.mean_iters = int(mean_iters)
        self.gmr_iters = int(gmr_iters)
        self.priors_: torch.Tensor | None = None
        self.time_means_: torch.Tensor | None = None
        self.spd_means_: torch.Tensor | None = None
        self.covariances_: torch.Tensor | None = None
        self.reg_diag_: torch.Tensor | None = None
        self.metadata: dict[str, Any] = {}  # what the data were (e.g. robot, kind, time unit); saved
        self.n_iter_ = 0
        self.converged_ = False
        self.log_likelihood_history_: list[float] = []

    # ------------------------------------------------------------------ fitting
    def get_config(self) -> dict[str, Any]:
        return {
            "n_components": self.n_components,
            "reg": self.reg,
            "max_iter": self.max_iter,
            "tol": self.tol,
            "mean_iters": self.mean_iters,
            "gmr_iters": self.gmr_iters,
        }

    @property
    def dim(self) -> int:
        """d, the size of the SPD matrices."""
        require_fitted(self)
        return self.spd_means_.shape[-1]

    def _tangent(self, means: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """mandel(Log_{M_k} X_n) for every pair: (K, d, d), (N, d, d) -> (N, K, m)."""
        return mandel(log_map(means[None], x[:, None], validate=False))

    def _m_step_means(
        self, x: torch.Tensor, h: torch.Tensor, nk: torch.Tensor, tangent: torch.Tensor
    ) -> torch.Tensor:
        """Gauss-Newton weighted Karcher means; `tangent` is Log at the current means."""
        means = self.spd_means_
        for it in range(self.mean_iters):
            if it > 0:
                tangent = self._tangent(means, x)
            step = (h[..., None] * tangent).sum(0) / nk[:, None]
            means = exp_map(means, unmandel(step), validate=False)
            if float(step.abs().max()) < 1e-9:
                break
        return means

    def fit(self, t: Any, X: Any) -> SPDGMM:
        """Fit to t (N,) and X (N, d, d) SPD; returns self. Initialised with K equal-count time bins."""
        t, x = check_fit_inputs(t, X, self.n_components, spd=True)
        n, d = x.shape[0], x.shape[-1]
        k = self.n_components

        global_mean = karcher_mean(x, validate=False)
        spread = mandel(log_map(global_mean, x, validate=False)).square().mean()
        self.reg_diag_ = self.reg * torch.cat(
            [t.var(unbiased=False).reshape(1), spread.clamp_min(1e-12).expand(d * (d + 1) // 2)]
        )

        labels = time_bins(t, k)
        h = torch.nn.functional.one_hot(labels, k).to(torch.float64)
        nk = h.sum(0)
        self.time_means_ = (h * t[:, None]).sum(0) / nk
        self.spd_means_ = torch.stack([karcher_mean(x[labels == j], validate=False) for j in range(k)])
        tangent = self._tangent(self.spd_means_, x)
        self.priors_ = nk / n
        self.covariances_ = self._covariances(t, tangent, h, nk)

        self.log_likelihood_history_ = []
        self.converged_ = False
        for it in range(1, self.max_iter + 1):
            logp = self._log_joint(t, tangent)
            ll = torch.logsumexp(logp, dim=-1)
            self.log_likelihood_history_.append(float(ll.mean()))
            self.n_iter_ = it
            if it > 1 and abs(self.log_likelihood_history_[-1] - self.log_likelihood_history_[-2]) < self.tol:
                self.converged_ = True
                break
            h = torch.softmax(logp, dim=-1)
            nk = h.sum(0).clamp_min(1e-10)
            self.priors_ = nk / n
            self.time_means_ = (h * t[:, None]).sum(0) / nk
            self.spd_means_ = self._m_step_means(x, h, nk, tangent)
            tangent = self._tangent(self.spd_means_, x)
            self.covariances_ = self._covariances(t, tangent, h, nk)
        return self

    def _covariances(
        self, t: torch.Tensor, tangent: torch.Tensor, h: torch.Tensor, nk: torch.Tensor
    ) -> torch.Tensor:
        u = torch.cat([(t[:, None] - self.time_means_[None])[..., None], tangent], dim=-1)  # (N, K, D)
        cov = torch.einsum("nk,nki,nkj->kij", h, u, u) / nk[:, None, None]
        return 0.5 * (cov + cov.mT) + torch.diag(self.reg_diag_)

    def _log_joint(self, t: torch.Tensor, tangent: torch.Tensor) -> torch.Tensor:
        """log pi_k + log N(u_nk | 0, Sigma_k): (N, K)."""
        u = torch.cat([(t[:, None] - self.time_means_[None])[..., None], tangent], dim=-1)
        return torch.log(self.priors_) + log_gaussian(u, self.covariances_)

    def log_likelihood(self, t: Any, X: Any) -> float:
        """Total log-likelihood of the samples (t (N,), X (N, d, d)) under the tangent-space model."""
        require_fitted(self)
        t, x = check_samples(t, X, spd=True)
        check_model_dim(x, self.dim)
        return float(torch.logsumexp(self._log_joint(t, self._tangent(self.spd_means_, x)), dim=-1).sum())

    # --------------------------------------------------------------- regression
    def regress(self, t_query: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """Time-driven SPD-GMR: t (M,) -> (means (M, d, d) SPD, covariances (M, m, m)).

        Each covariance is the conditional covariance in Mandel coordinates of the tangent space
        at the returned mean. The mean is the fixed point of x <- Exp_x(sum_k h_k u_k) with
        u_k = mandel(Log_x M_k) + Sigma~_Mt,k / Sigma_tt,k (t - mu_t,k), where Sigma~_k is Sigma_k
        parallel-transported from M_k to x.
        """
        require_fitted(self)
        t = check_query(t_query)
        sig_tt = self.covariances_[:, 0, 0]
        h = time_responsibilities(t, self.priors_, self.time_means_, sig_tt)  # (M, K)
        dt = t[:, None] - self.time_means_[None]  # (M, K)
        x = self.spd_means_[h.argmax(-1)]  # (M, d, d)
        for _ in range(self.gmr_iters):
            u, _, _ = self._gmr_terms(x, dt)
            step = (h[..., None] * u).sum(1)
            x = exp_map(x, unmandel(step), validate=False)
            if float(step.abs().max()) < 1e-12:
                break
            if not bool(torch.isfinite(x).all()):
                raise InvalidInputError(self._overflow_message(t, x))
        u, sig_mt, sig_mm = self._gmr_terms(x, dt)
        ubar = (h[..., None] * u).sum(1)
        cond = sig_mm - sig_mt[..., :, None] * sig_mt[..., None, :] / sig_tt[None, :, None, None]
        second = cond + u[..., :, None] * u[..., None, :]
        cov = (h[..., None, None] * second).sum(1) - ubar[..., :, None] * ubar[..., None, :]
        return x, 0.5 * (cov + cov.mT)

    def _overflow_message(self, t: torch.Tensor, x: torch.Tensor) -> str:
        bad = t[~torch.isfinite(x).all(dim=(-2, -1))]
        mu, sd = self.time_means_, self.covariances_[:, 0, 0].sqrt()
        lo, hi = float((mu - 2 * sd).min()), float((mu + 2 * sd).max())
        return (
            f"SPD-GMR overflowed at t = {float(bad[0]):.4g}: the query is too far outside the time range "
            f"the model was fitted on (about [{lo:.4g}, {hi:.4g}]); query inside or near that range"
        )

    def _gmr_terms(
        self, x: torch.Tensor, dt: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """u_k (M, K, m) and the blocks Sigma_Mt (M, K, m), Sigma_MM (M, K, m, m) transported to x."""
        means = self.spd_means_[None]  # (1, K, d, d)
        xs = x[:, None]  # (M, 1, d, d)
        trans = congruence_matrix(transport_operator(means, xs, validate=False))  # (M, K, m, m)
        sig_mt = (trans @ self.covariances_[None, :, 1:, 0:1]).squeeze(-1)
        sig_mm = trans @ self.covariances_[None, :, 1:, 1:] @ trans.mT
        logs = mandel(log_map(xs, means, validate=False))
        u = logs + sig_mt * (dt / self.covariances_[None, :, 0, 0])[..., None]
        return u, sig_mt, sig_mm

    # ------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        require_fitted(self)
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "config": self.get_config(),
            "dim": self.dim,
            "priors": tensor_to_list(self.priors_),
            "time_means": tensor_to_list(self.time_means_),
            "spd_means": tensor_to_list(self.spd_means_),
            "covariances": tensor_to_list(self.covariances_),
            "reg_diag": tensor_to_list(self.reg_diag_),
            "metadata": self.metadata,
            **fit_history(self),
        }

    def save(self, path: str | Path) -> Path:
        """Write the model as JSON (floats round-trip exactly); atomic."""
        return write_json_atomic(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "data") -> SPDGMM:
        check_model_format(data, FORMAT, FORMAT_VERSION, source, "an SPDGMM")
        try:
            model = cls(**data["config"])
            k, d = model.n_components, int(data["dim"])
            m = d * (d + 1) // 2
            model.priors_ = list_to_tensor(data["priors"], "priors", (k,))
            model.time_means_ = list_to_tensor(data["time_means"], "time_means", (k,))
            model.spd_means_ = check_spd(
                list_to_tensor(data["spd_means"], "spd_means", (k, d, d)), "spd_means"
            )
            model.covariances_ = list_to_tensor(data["covariances"], "covariances", (k, 1 + m, 1 + m))
            model.reg_diag_ = list_to_tensor(data["reg_diag"], "reg_diag", (1 + m,))
            restore_fit_history(model, data)
            model.metadata = dict(data.get("metadata", {}))
        except KeyError as err:
            raise FileFormatError(f"{source} lacks the SPDGMM field {err.args[0]!r}") from err
        except ManidpError as err:
            raise FileFormatError(f"{source}: {err}") from err
        except (TypeError, ValueError) as err:  # unknown config keys, values that are not numbers
            raise FileFormatError(f"{source} is not a valid SPDGMM file ({err})") from err
        try:
            check_spd(model.covariances_, "covariances")
        except ManidpError as err:
            raise FileFormatError(f"{source}: {err}") from err
        check_loaded_model(model, source, "SPDGMM")
        return model

    @classmethod
    def load(cls, path: str | Path) -> SPDGMM:
        """Read a model written by `save` (JSON only, nothing is unpickled)."""
        return cls.from_dict(read_json(path, "SPDGMM"), source=str(path))
