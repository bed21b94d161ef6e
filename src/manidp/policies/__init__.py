"""Policies: one folder per method, all with the same API (reset, select_action, predict_action_chunk,
compute_loss, save_pretrained / from_pretrained); `load_policy` opens any saved folder; `POLICIES`
names the trainable ones."""

from manidp.policies.loading import load_policy
from manidp.policies.registry import POLICIES, policy_classes

__all__ = ["POLICIES", "load_policy", "policy_classes"]
