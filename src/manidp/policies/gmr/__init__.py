"""The classical time-driven GMM-GMR policy in Euclidean joint space (a baseline of the paper)."""

from manidp.policies.gmr.config import GMRConfig
from manidp.policies.gmr.fitting import fit_gmr_policy, load_demonstrations
from manidp.policies.gmr.policy import GMRPolicy

__all__ = ["GMRConfig", "GMRPolicy", "fit_gmr_policy", "load_demonstrations"]
