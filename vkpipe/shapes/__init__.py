"""Shapes: one file per parametric surface (placeholder; filled in by the shapes work)."""
