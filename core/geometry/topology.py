"""Edge topology of a triangle mesh, from sorted edge arrays (no loops over triangles).

Every later step (manifold checks, dihedral angles, region growing) works on the unique
undirected edges and the one or two faces beside each, so they are computed once here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


@dataclass
class Topology:
    """Unique edges (E, 2) with their faces (E, 2; -1 where an edge is on the boundary)."""

    edges: np.ndarray
    edge_faces: np.ndarray
    face_edges: np.ndarray  # (F, 3): edge index of each face's side (v0v1, v1v2, v2v0)
    n_vertices: int
    n_nonmanifold_edges: int
    nonmanifold_example: tuple[int, int]
    n_inconsistent_edges: int
    inconsistent_example: tuple[int, int]

    @property
    def is_closed(self) -> bool:
        return bool(len(self.edges)) and bool((self.edge_faces[:, 1] >= 0).all())

    @property
    def interior(self) -> np.ndarray:
        """Indices of edges with two faces."""
        return np.flatnonzero(self.edge_faces[:, 1] >= 0)

    def vertex_adjacency(self) -> sp.csr_matrix:
        """Symmetric vertex-vertex adjacency (V, V) with ones on mesh edges."""
        e = self.edges
        n = self.n_vertices
        data = np.ones(2 * len(e))
        return sp.csr_matrix((data, (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))


def topology(faces: np.ndarray, n_vertices: int) -> Topology:
    """Edges, edge-face incidence, and counts of non-manifold and inconsistently wound edges."""
    n_faces = len(faces)
    directed = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)  # (3F, 2)
    lo = directed.min(axis=1)
    hi = directed.max(axis=1)
    key = lo * np.int64(n_vertices) + hi
    # one stable sort of the edge keys gives the unique edges, each side's edge and the sides of
    # each edge in face order
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    first = np.r_[True, sorted_key[1:] != sorted_key[:-1]] if len(key) else np.zeros(0, dtype=bool)
    starts = np.flatnonzero(first)
    uniq = sorted_key[starts]
    counts = np.diff(np.r_[starts, len(key)])
    inverse = np.empty(len(key), dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    edges = np.c_[uniq // n_vertices, uniq % n_vertices]
    face_of = np.repeat(np.arange(n_faces), 3)
    edge_faces = np.full((len(uniq), 2), -1, dtype=np.int64)
    edge_faces[:, 0] = face_of[order[starts]]
    two = counts >= 2
    edge_faces[two, 1] = face_of[order[starts[two] + 1]]
    nonmanifold = np.flatnonzero(counts > 2)
    # consistent winding: the two faces of an interior edge traverse it in opposite directions
    forward = directed[:, 0] < directed[:, 1]
    fwd_a = forward[order[starts[two]]]
    fwd_b = forward[order[starts[two] + 1]]
    inconsistent = np.flatnonzero(two & (counts == 2))[fwd_a[counts[two] == 2] == fwd_b[counts[two] == 2]]
    return Topology(
        edges=edges,
        edge_faces=edge_faces,
        face_edges=inverse.reshape(n_faces, 3),
        n_vertices=n_vertices,
        n_nonmanifold_edges=int(len(nonmanifold)),
        nonmanifold_example=tuple(int(x) for x in edges[nonmanifold[0]]) if len(nonmanifold) else (-1, -1),
        n_inconsistent_edges=int(len(inconsistent)),
        inconsistent_example=tuple(int(x) for x in edges[inconsistent[0]]) if len(inconsistent) else (-1, -1),
    )


def face_adjacency(topo: Topology, n_faces: int, keep: np.ndarray | None = None) -> sp.csr_matrix:
    """Face-face adjacency across interior edges (optionally only edges where ``keep`` is true)."""
    idx = topo.interior
    if keep is not None:
        idx = idx[keep[idx]]
        # keep is indexed by edge
    a, b = topo.edge_faces[idx, 0], topo.edge_faces[idx, 1]
    data = np.ones(2 * len(idx))
    return sp.csr_matrix((data, (np.r_[a, b], np.r_[b, a])), shape=(n_faces, n_faces))


def boundary_loops(faces: np.ndarray, n_vertices: int) -> list[np.ndarray]:
    """The border of a patch of faces as ordered vertex loops (longest first).

    A strip's shape is told by its border: one loop for a band with ends, two for a ring (a
    tray's wall all round). Walks each closed chain of boundary edges; a chain that does not close
    (a pinched border) is returned as walked."""
    topo = topology(np.asarray(faces, dtype=np.int64), n_vertices)
    border = topo.edges[topo.edge_faces[:, 1] < 0]
    if not len(border):
        return []
    nxt: dict[int, list[int]] = {}
    for a, b in border.tolist():
        nxt.setdefault(a, []).append(b)
        nxt.setdefault(b, []).append(a)
    seen: set[int] = set()
    loops = []
    for start in nxt:
        if start in seen:
            continue
        loop, prev, v = [start], -1, start
        seen.add(start)
        while True:
            step = [w for w in nxt[v] if w != prev and w not in seen]
            if not step:
                break
            prev, v = v, step[0]
            seen.add(v)
            loop.append(v)
        loops.append(np.array(loop, dtype=np.int64))
    return sorted(loops, key=len, reverse=True)


def orient_faces(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Faces rewound so that neighbours across every two-face edge agree (each connected piece
    keeps the winding of its first face). A mesher meshes each CAD face in its own parametric
    direction, so a shell's triangles need not agree until this is done."""
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    faces = np.asarray(faces, dtype=np.int64).copy()
    topo = topology(faces, n_vertices)
    two = topo.interior
    fa, fb = topo.edge_faces[two, 0], topo.edge_faces[two, 1]
    # does each face traverse the edge from its lower to its higher vertex?
    lo = topo.edges[two, 0]
    fwd = []
    for f_ in (fa, fb):
        tri = faces[f_]
        pos = np.argmax(tri == lo[:, None], axis=1)
        fwd.append(tri[np.arange(len(tri)), (pos + 1) % 3] == topo.edges[two, 1])
    same = (fwd[0] == fwd[1]).astype(np.int8)
    nf = len(faces)
    adj = sp.csr_matrix((np.r_[same, same] + 1, (np.r_[fa, fb], np.r_[fb, fa])), shape=(nf, nf))
    n_comp, comp = connected_components(adj, directed=False)
    flip = np.zeros(nf, dtype=bool)
    seen = np.zeros(nf, dtype=bool)
    _, starts = np.unique(comp, return_index=True)
    for start in starts.tolist():
        if seen[start]:
            continue
        order, pred = breadth_first_order(adj, start, directed=False, return_predecessors=True)
        seen[order] = True
        if len(order) < 2:
            continue
        rel = np.asarray(adj[pred[order[1:]], order[1:]]).ravel() == 2  # True: child must differ from parent
        fl = flip
        for child, parent, r in zip(order[1:].tolist(), pred[order[1:]].tolist(), rel.tolist()):
            fl[child] = fl[parent] ^ r
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return faces
