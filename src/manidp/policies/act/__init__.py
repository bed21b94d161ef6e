"""ACT (Zhao et al. 2023): the Action Chunking Transformer trained as a conditional VAE."""

from manidp.policies.act.config import PRESETS, ACTConfig
from manidp.policies.act.model import ACTModel, kl_divergence
from manidp.policies.act.policy import ACTPolicy, TemporalEnsembler

__all__ = ["PRESETS", "ACTConfig", "ACTModel", "ACTPolicy", "TemporalEnsembler", "kl_divergence"]
