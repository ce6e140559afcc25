"""Asymmetric multi-agent benchmarks of the PEnGUiN paper as Gymnasium IDs."""
