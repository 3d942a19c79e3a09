"""Lateral offset of the implement from the target row: per-frame measurement and the temporal filter."""
