"""Policies: one folder per method, all with the same API (reset, select_action, predict_action_chunk,
compute_loss, save_pretrained / from_pretrained)."""
