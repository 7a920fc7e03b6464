"""Closest points on a triangle mesh (the goal mesh of Alg. 1's Hausdorff error, Eq. 4).

Launched by :meth:`kp_warp.simplify.hausdorff.HausdorffError.nearest_face`, one thread per
query point, against Warp's BVH of the mesh (``wp.Mesh``).
"""

from __future__ import annotations

import warp as wp


@wp.kernel
def closest_face(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    max_dist: float,
    # outputs
    face: wp.array(dtype=int),
):
    """face[i] = the triangle of the mesh that holds the point closest to points[i]
    (float32, Warp's mesh), or -1 where none lies within ``max_dist`` metres; dim = P."""
    i = wp.tid()
    q = wp.mesh_query_point_no_sign(mesh, points[i], max_dist)
    if q.result:
        face[i] = q.face
    else:
        face[i] = -1
