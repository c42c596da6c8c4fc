"""What the mesh file tests share: a small closed solid and a fresh mesh-file cache."""
from __future__ import annotations

import numpy as np
import pytest

from vkpipe.shapes import mesh_files

# A regular tetrahedron-like solid, counter-clockwise seen from outside.
TETRA_P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


@pytest.fixture(autouse=True)
def fresh_cache():
    """Each test reads its files itself, not from an earlier test's cache."""
    mesh_files.clear_cache()
    yield
    mesh_files.clear_cache()
