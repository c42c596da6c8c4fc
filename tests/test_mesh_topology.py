"""What a mesh's arrays say about it as a whole: vertices welded into points to within
2^-16 of the mesh's size, closed meshes (watertight, consistent, outward) recognized
whatever their seams, and the expected answers from geometry (a sphere encloses a
volume, a cylinder without caps does not), not from the code under test."""
from __future__ import annotations

import numpy as np
import pytest

from vkpipe.shapes.mesh import MeshShape
from vkpipe.shapes.mesh_topology import WELD_CELL, weld
from vkpipe.surfaces import make_surface, tessellate

TETRA_P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def split_corner(offset: float) -> tuple[np.ndarray, np.ndarray]:
    """The tetrahedron with its last face using a copy of vertex 1, moved by ``offset``
    (a seam: the copy would carry other texture coordinates)."""
    positions = np.concatenate([TETRA_P, TETRA_P[1:2] + [offset, 0.0, 0.0]])
    faces = TETRA_F.copy()
    faces[3] = [4, 2, 3]
    return positions, faces


def test_copies_within_rounding_are_one_point_and_the_mesh_is_closed():
    positions, faces = split_corner(3e-8)                # float32 rounding, far below 2^-16
    assert weld(positions.astype(np.float32)).tolist() == [0, 1, 2, 3, 1]
    assert MeshShape(positions, faces).closed


def test_copies_farther_apart_are_two_points_and_the_mesh_is_open():
    positions, faces = split_corner(1e-3)
    assert weld(positions.astype(np.float32)) is None
    assert not MeshShape(positions, faces).closed


def test_a_pair_across_a_cell_boundary_is_still_one_point():
    """Extent 1: cells of 2^-16, the first grid's boundaries at (k + 1/2) 2^-16; two
    float32 values on either side of one are joined by the second grid."""
    boundary = np.float32((1000 + 0.5) * WELD_CELL)
    below, above = np.nextafter(boundary, np.float32(0)), np.nextafter(boundary, np.float32(1))
    positions = np.array([[0, 0, 0], [1, 1, 1], [below, 0.5, 0.5], [above, 0.5, 0.5]], dtype=np.float32)
    assert weld(positions).tolist() == [0, 1, 2, 2]


def test_points_a_cell_apart_in_a_chain_all_join():
    # In cells: 99.9, 100.2, 100.7. Rounded: 100, 100, 101 (the first two share a cell);
    # floored: 99, 100, 100 (the last two do). One point, by the two links.
    cell = WELD_CELL
    positions = np.array([[0, 0, 0], [1, 1, 1], [99.9 * cell, 0.5, 0.5], [100.2 * cell, 0.5, 0.5],
                          [100.7 * cell, 0.5, 0.5]], dtype=np.float32)
    labels = weld(positions).tolist()
    assert labels[:2] == [0, 1] and labels[2] == labels[3] == labels[4] == 2


@pytest.mark.parametrize("name, closed", [("sphere", True), ("torus", True), ("cylinder", False),
                                          ("cone", False), ("plane", False), ("flag", False),
                                          ("mobius", False)])
@pytest.mark.parametrize("grid", [(16, 8), (48, 20)])
def test_tessellated_built_in_surfaces_are_closed_exactly_when_they_enclose_a_volume(name, closed, grid):
    """Their grids repeat the seam column (cos 2π against cos 0) and collapse the
    sphere's poles into fans of degenerate triangles."""
    mesh = tessellate(make_surface(name, {}), *grid)
    assert MeshShape(mesh.positions, mesh.indices, normals=mesh.normals).closed is closed
    flipped = np.asarray(mesh.indices).reshape(-1, 3)[:, ::-1]
    assert not MeshShape(mesh.positions, flipped).closed      # wound inward: never closed


def test_a_soup_of_a_closed_solid_is_closed_and_smooth():
    sphere = tessellate(make_surface("sphere", {}), 24, 12)
    corners = np.asarray(sphere.positions)[np.asarray(sphere.indices).reshape(-1)]
    soup = MeshShape(corners, np.arange(len(corners)))
    assert soup.closed
    # Smooth by point: at a unit sphere's vertex the area-weighted normal is close to
    # the radius, the same at every copy of that point.
    assert (np.einsum("ij,ij->i", soup.normals, corners / np.linalg.norm(corners, axis=1)[:, None]) > 0.98).all()
