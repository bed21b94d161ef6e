"""Policies: one folder per method, all with the same API (reset, select_action, predict_action_chunk,
compute_loss, save_pretrained / from_pretrained); `load_policy` opens any saved folder."""

from manidp.policies.loading import load_policy

__all__ = ["load_policy"]
