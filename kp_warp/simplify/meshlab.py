"""Optional backend: pymeshlab's quadric edge collapse, the authors' tool (docs/paper.md).

pymeshlab (GPL-3) is never imported by the library itself: each call runs in a fresh
child process (multiprocessing "spawn"), because pymeshlab keeps state between calls in one
process. It is the reference our own QEM is measured against, not the default engine.
Settings as the authors ran it: planar quadric on, planar weight 1e-5, optimal placement,
chained from 200 faces down through the requested counts.
"""

from __future__ import annotations

import numpy as np

from kp_warp.simplify.cloth import Snapshot


def _child(goal_q, faces, counts, conn):
    try:
        import pymeshlab

        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=goal_q, face_matrix=faces.astype(np.int32)))
        results = []
        for target in [200] + sorted(set(counts), reverse=True):
            ms.meshing_decimation_quadric_edge_collapse(
                targetfacenum=int(target), planarquadric=True, planarweight=1e-5, optimalplacement=True,
                preservenormal=True, autoclean=True)
            m = ms.current_mesh()
            if target in counts:
                results.append((np.array(m.vertex_matrix()), np.array(m.face_matrix())))
        conn.send(("ok", results))
    except Exception as exc:  # reported to the parent
        conn.send(("error", repr(exc)))
    finally:
        conn.close()


def pymeshlab_snapshots(goal_q: np.ndarray, faces: np.ndarray, counts: list[int], timeout: float = 120.0) -> list[Snapshot]:
    """Decimate with pymeshlab in a child process, one mesh per requested face count.

    Args:
        goal_q: (N, 3) goal positions, metres.
        faces: (F, 3) int.
        counts: target face counts.
        timeout: seconds before the child is killed.

    Returns:
        snapshots ascending in face count (duplicates dropped); ``vertex_ids`` are the
        nearest particles, ``q`` the vertices pymeshlab placed.
    """
    import multiprocessing as mp

    from scipy.spatial import cKDTree

    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(np.asarray(goal_q, np.float64), np.asarray(faces), list(counts), child))
    proc.start()
    child.close()
    if not parent.poll(timeout):
        proc.kill()
        proc.join()
        raise RuntimeError(f"pymeshlab did not answer within {timeout} s")
    status, payload = parent.recv()
    proc.join()
    if status != "ok":
        raise RuntimeError(f"pymeshlab failed: {payload}")
    tree = cKDTree(goal_q)
    snaps: dict[int, Snapshot] = {}
    for v, f in payload:
        if len(f) and len(f) not in snaps:
            snaps[len(f)] = Snapshot(tree.query(v)[1].astype(np.int64), f.astype(np.int64), q=v)
    return [snaps[c] for c in sorted(snaps)]
