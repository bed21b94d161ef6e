"""Flat time-driven GMM/GMR over [t, vech(X)]: the paper's "GMM-GMR" baseline for BME profiles.

The matrices are treated as vectors in Euclidean space (`VectorGMM` on vech(X)), so regressed
"ellipsoids" are weighted sums of linear regressions and may leave the SPD cone. `regress`
returns them as they are; use `manidp.spd.is_spd` to count the ones that left it.
"""

from __future__ import annotations

from typing import Any

import torch

from manidp.learning.gaussian import check_model_dim, check_samples, require_fitted
from manidp.learning.vector_gmm import VectorGMM
from manidp.spd.mandel import dim_from_size, unvech, vech


class EuclideanGMM(VectorGMM):
    """Gaussian mixture over z = [t, vech(X)] with EM and time-driven GMR, in flat space.

    Same interface as `SPDGMM`. `reg` is relative: `reg * var(z_i)` is added to each diagonal
    entry of every covariance. X only needs to be symmetric (it is not required to be SPD).
    """

    FORMAT = "manidp.EuclideanGMM"
    FORMAT_VERSION = 1

    @property
    def dim(self) -> int:
        """d, the size of the d x d matrices."""
        require_fitted(self)
        return dim_from_size(self.means_.shape[-1] - 1, "model mean")

    @staticmethod
    def _feature_size(dim: int) -> int:
        return dim * (dim + 1) // 2

    def _samples(self, t: Any, X: Any) -> torch.Tensor:
        t, x = check_samples(t, X, spd=False)
        if self.priors_ is not None:
            check_model_dim(x, self.dim)
        return torch.cat([t[:, None], vech(0.5 * (x + x.mT))], dim=-1)

    def fit(self, t: Any, X: Any) -> EuclideanGMM:
        """Fit to t (N,) and symmetric X (N, d, d); returns self. Initialised with K time bins."""
        self.priors_ = None  # refitting may change d
        return self._fit_z(self._samples(t, X))

    def log_likelihood(self, t: Any, X: Any) -> float:
        """Total log-likelihood of the samples (t (N,), X (N, d, d))."""
        return super().log_likelihood(t, X)

    def regress(self, t_query: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat GMR: t (M,) -> (matrices (M, d, d), not necessarily SPD; covariances (M, m, m)).

        The covariances are in vech coordinates (`manidp.spd.vech`)."""
        mean, cov = self._regress_y(t_query)
        return unvech(mean), cov
