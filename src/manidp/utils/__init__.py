"""Small helpers shared by every layer (tensor conversion, atomic file writes)."""
