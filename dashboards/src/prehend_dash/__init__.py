"""Prehend live dashboard (Dash) and static snapshots (matplotlib)."""
