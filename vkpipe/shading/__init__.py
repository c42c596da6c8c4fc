"""Shading models: one file per model (placeholder)."""
