"""Tools beside the renderer: accuracy sweeps and studies (placeholder)."""
