"""Pieces shared by the SPD and the Euclidean time-driven GMM/GMR."""

from __future__ import annotations

import math
from typing import Any

import torch

from manidp.errors import FileFormatError, InvalidInputError, NotFittedError, ShapeError
from manidp.spd.checks import check_spd
from manidp.utils.tensor import as_float64, check_finite


def log_gaussian(u: torch.Tensor, cov: torch.Tensor) -> torch.Tensor:
    """log N(u | 0, cov) for u (..., K, D) and cov (K, D, D) -> (..., K)."""
    chol = torch.linalg.cholesky(cov)
    k, d = u.shape[-2:]
    # one triangular solve per component with all samples as right-hand sides (K, D, M): the
    # same arithmetic as per-sample solves, without broadcasting the factor over the samples
    rhs = u.reshape(-1, k, d).permute(1, 2, 0)
    maha = torch.linalg.solve_triangular(chol, rhs, upper=False).square().sum(1).mT.reshape(u.shape[:-1])
    half_logdet = torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    return -0.5 * maha - half_logdet - 0.5 * d * math.log(2 * math.pi)


def time_responsibilities(
    t: torch.Tensor, priors: torch.Tensor, time_means: torch.Tensor, time_vars: torch.Tensor
) -> torch.Tensor:
    """GMR weights h_k(t) ∝ pi_k N(t | mu_t,k, sigma_tt,k): t (M,) -> (M, K), rows sum to 1."""
    dt = t[:, None] - time_means[None, :]
    logp = torch.log(priors) - 0.5 * dt.square() / time_vars - 0.5 * torch.log(2 * math.pi * time_vars)
    return torch.softmax(logp, dim=-1)


def time_bins(t: torch.Tensor, n_components: int) -> torch.Tensor:
    """Label (N,) in [0, K) splitting the samples into K equal-count bins of increasing time."""
    order = torch.argsort(t, stable=True)
    labels = torch.empty_like(order)
    labels[order] = torch.div(torch.arange(t.shape[0]) * n_components, t.shape[0], rounding_mode="floor")
    return labels


def check_samples(t: Any, x: Any, *, spd: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Validate samples (t (N,), X (N, d, d)); return them as float64 tensors."""
    t = as_float64(t, "t")
    if t.ndim != 1:
        raise ShapeError(f"t must be a 1-D array of N time stamps, got shape {tuple(t.shape)}")
    check_finite(t, "t")
    x = check_spd(x, "X") if spd else as_float64(x, "X")
    if x.ndim != 3 or x.shape[-1] != x.shape[-2]:
        raise ShapeError(f"X must have shape (N, d, d), got {tuple(x.shape)}")
    if not spd:
        check_finite(x, "X")
    if x.shape[0] != t.shape[0]:
        raise ShapeError(
            f"t and X must have the same length N, got {t.shape[0]} time stamps and {x.shape[0]} matrices"
        )
    return t, x


def check_vector_samples(t: Any, y: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """Validate samples (t (N,), Y (N, m)); return them as float64 tensors."""
    t = as_float64(t, "t")
    if t.ndim != 1:
        raise ShapeError(f"t must be a 1-D array of N time stamps, got shape {tuple(t.shape)}")
    check_finite(t, "t")
    y = as_float64(y, "Y")
    if y.ndim != 2 or y.shape[-1] < 1:
        raise ShapeError(f"Y must have shape (N, m) with m >= 1, got {tuple(y.shape)}")
    check_finite(y, "Y")
    if y.shape[0] != t.shape[0]:
        raise ShapeError(
            f"t and Y must have the same length N, got {t.shape[0]} time stamps and {y.shape[0]} vectors"
        )
    return t, y


def check_fit_inputs(t: Any, x: Any, n_components: int, *, spd: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """`check_samples`, plus: at least one sample per component and more than one time stamp."""
    t, x = check_samples(t, x, spd=spd)
    if t.shape[0] < n_components:
        raise InvalidInputError(
            f"got {t.shape[0]} samples for {n_components} components; need at least one sample per component"
        )
    if float(t.max() - t.min()) <= 0.0:
        raise InvalidInputError("t must take more than one value (every sample has the same time stamp)")
    return t, x


def check_model_dim(x: torch.Tensor, dim: int) -> None:
    if x.shape[-1] != dim:
        raise ShapeError(f"X holds {x.shape[-1]}x{x.shape[-1]} matrices; the model is for {dim}x{dim}")


def check_query(t: Any) -> torch.Tensor:
    t = as_float64(t, "t_query")
    if t.ndim == 0:
        t = t[None]
    if t.ndim != 1:
        raise ShapeError(f"t_query must be a scalar or a 1-D array of times, got shape {tuple(t.shape)}")
    check_finite(t, "t_query")
    return t


def require_fitted(model: Any) -> None:
    if getattr(model, "priors_", None) is None:
        raise NotFittedError(f"{type(model).__name__} is not fitted yet: call fit(t, X) or load(path) first")


def tensor_to_list(x: torch.Tensor) -> list:
    return x.detach().cpu().tolist()


def list_to_tensor(value: Any, name: str, shape: tuple[int, ...]) -> torch.Tensor:
    t = torch.tensor(value, dtype=torch.float64)
    if tuple(t.shape) != shape:
        raise ShapeError(f"field {name!r} has shape {tuple(t.shape)}, expected {shape}")
    return t


def check_model_format(data: Any, fmt: str, version: int, source: str, what: str) -> None:
    """Raise FileFormatError unless `data` is a dict with the given format and version."""
    if not isinstance(data, dict) or data.get("format") != fmt:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise FileFormatError(f"{source} is not {what} file (format {found!r}, expected {fmt!r})")
    if data.get("version") != version:
        raise FileFormatError(f"{source} has {what} format version {data.get('version')}, expected {version}")


def fit_history(model: Any) -> dict[str, Any]:
    """The EM run's record, as saved with a model."""
    return {
        "n_iter": model.n_iter_,
        "converged": model.converged_,
        "log_likelihood_history": model.log_likelihood_history_,
    }


def restore_fit_history(model: Any, data: dict[str, Any]) -> None:
    model.n_iter_ = int(data.get("n_iter", 0))
    model.converged_ = bool(data.get("converged", False))
    model.log_likelihood_history_ = [float(v) for v in data.get("log_likelihood_history", [])]


def check_loaded_model(model: Any, source: str, what: str) -> None:
    """Values a saved model must hold: priors finite, >= 0 and summing to 1, time means finite."""
    priors = model.priors_
    if (
        not bool(torch.isfinite(priors).all())
        or bool((priors < 0).any())
        or abs(float(priors.sum()) - 1) > 1e-6
    ):
        raise FileFormatError(
            f"{source}: {what} priors must be finite, >= 0 and sum to 1, got {priors.tolist()}"
        )
    for name in ("time_means_", "means_", "reg_diag_"):
        value = getattr(model, name, None)
        if value is not None and not bool(torch.isfinite(value).all()):
            raise FileFormatError(f"{source}: {what} field {name.rstrip('_')!r} holds NaN or inf")
