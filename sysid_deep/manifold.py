"""Isomap over the frames' overlap graph, exact or by landmarks (``pretraining="isomap"``).

Two frames are neighbours when their normalised correlation (of the frames as given,
not centred) exceeds ``overlap``, and the length of their edge is one minus it. For
an object moving on a dark background the correlation is the share of the object
the two frames have in common: frames of the object far apart do not overlap and are
*all* equally far in Euclidean distance, so a graph of nearest Euclidean neighbours
joins frames of distant positions and folds the embedding, while the overlap graph
joins only frames of near positions. For a translating square ``1 - correlation``
grows as ``(|dx| + |dy|) / side`` for small shifts, a length the paths add up
(Donoho and Grimes 2005: the image manifolds of translated objects are isometric to
their domain), and the embedding is the position up to a rigid motion and scale; for
a rotating arm it is a ring.

Two ways to the embedding, one front door (:func:`manifold_embedding`):

- ``"exact"``: classical scaling of every pair's shortest path (Tenenbaum, de Silva
  and Langford 2000), from the dense ``N x N`` correlations: about ``50 N^2`` bytes at
  the peak and an ``O(N^3)`` eigendecomposition;
- ``"landmark"`` (de Silva and Tenenbaum 2003): the graph is built sparsely, a block
  of rows at a time (:func:`overlap_graph`), the shortest paths are computed from
  ``L`` landmarks only (chosen one by one, each the frame farthest along the graph
  from those before it), the landmarks are embedded by classical scaling of their
  ``L x L`` squared paths, and every frame is placed by distance-based triangulation
  from its squared paths to the landmarks. Identical frames are one point, embedded
  once, and a graph in pieces is joined by a spanning tree of the pieces' most
  correlated frames. Memory is that of the block, the graph's edges and the ``L x N``
  paths, none of it ``N^2``.

``"auto"`` is exact up to :data:`EXACT_MAX_FRAMES` frames and landmark above, so the
pre-training of the paper-sized records (400 and 601 frames) is the exact one.
"""

import hashlib
import time
import warnings

import numpy as np

from .checks import check_choice, check_int, check_positive
from .exceptions import DataWarning, warn_external

__all__ = ["manifold_embedding", "overlap_graph", "landmark_mds", "OVERLAP", "EMBEDDING_SCALE",
           "EXACT_MAX_FRAMES", "N_LANDMARKS", "MAX_NEIGHBORS", "METHODS"]

#: Smallest normalised correlation of two frames that are neighbours in the overlap
#: graph (the share of a moving object they have in common).
OVERLAP = 0.1
#: The largest coordinate of a manifold embedding after scaling: the feature layer is
#: ``tanh``, and at 0.8 the targets sit in its range without saturating it.
EMBEDDING_SCALE = 0.8
#: ``method="auto"`` embeds up to this many frames exactly (about 50 MB at the peak),
#: more by landmarks.
EXACT_MAX_FRAMES = 1000
#: Landmarks of the landmark embedding (its paths take ``8 L N`` bytes: 19 MB for
#: 8000 frames).
N_LANDMARKS = 300
#: Each frame's most correlated neighbours kept in the landmark path's sparse graph,
#: so that its edges are at most ``2 N MAX_NEIGHBORS`` whatever the overlaps.
MAX_NEIGHBORS = 64
#: The values of ``method``.
METHODS = ("auto", "exact", "landmark")
#: Correlations held at once while the sparse graph is built (a block of rows).
_BLOCK_ENTRIES = 1_000_000
#: The length of an edge between two identical frames: positive, because a sparse
#: graph cannot hold an edge of length zero apart from a missing one.
_SHORTEST_EDGE = 1e-12


def _say(verbose, message):
    if verbose:
        print(f"[isomap] {message}", flush=True)


def _finish(E):
    """Centre, sign each coordinate by its largest entry, scale to :data:`EMBEDDING_SCALE`."""
    E = E - E.mean(axis=0)
    signs = np.sign(E[np.argmax(np.abs(E), axis=0), np.arange(E.shape[1])])
    E = E * np.where(signs == 0, 1.0, signs)
    return EMBEDDING_SCALE * E / max(np.max(np.abs(E)), 1e-12)


def _warn_pieces(label, overlap, extra=""):
    """Name the pieces of a graph of several (``label``: each frame's piece)."""
    n_pieces = int(label.max()) + 1
    if n_pieces > 1:
        sizes = np.sort(np.bincount(label))[::-1]
        warn_external(f"the frames' overlap graph (correlation > {overlap:g}{extra}) has {n_pieces} pieces, of "
                      f"{', '.join(map(str, sizes[:5]))}{', ...' if n_pieces > 5 else ''} frames: frames of "
                      "different pieces share no part of the picture, and Isomap places the pieces against "
                      "each other by their nearest frames only", DataWarning)
    return n_pieces


def _distinct(Y):
    """``(first, of_frame)``: the first frame of each distinct one, in order, and each frame's index among them.

    By a digest of each frame's bytes, so that no sorted copy of the frames is held
    (``np.unique(Y, axis=0)`` sorts one).
    """
    index, first = {}, []
    of_frame = np.empty(len(Y), dtype=int)
    for n, row in enumerate(Y):
        k = index.setdefault(hashlib.blake2b(np.ascontiguousarray(row).tobytes(), digest_size=16).digest(),
                             len(first))
        if k == len(first):
            first.append(n)
        of_frame[n] = k
    return np.asarray(first, dtype=int), of_frame


def _correlations(Y, norm, rows, columns=slice(None)):
    """The normalised correlations of the frames ``rows`` with the frames ``columns``.

    Divided by the norms after the product, so that no normalised copy of every frame is
    held; a blank frame correlates with nothing (0, not 0 / 0).
    """
    C = Y[rows] @ Y[columns].T
    scale = np.outer(norm[rows], norm[columns])
    return np.divide(C, scale, out=np.zeros_like(C), where=scale > 0)


def _blocks(N):
    """Slices of rows of about :data:`_BLOCK_ENTRIES` correlations with ``N`` frames each."""
    step = max(1, _BLOCK_ENTRIES // max(N, 1))
    return [slice(start, min(start + step, N)) for start in range(0, N, step)]


def overlap_graph(Y, overlap=OVERLAP, max_neighbors=MAX_NEIGHBORS):
    """The frames' overlap graph as a sparse matrix, built a block of rows at a time.

    Parameters
    ----------
    Y : ndarray, shape (N, M)
        Frames (flattened) in rows.
    overlap : float, default OVERLAP (0.1)
        Smallest normalised correlation of two neighbours.
    max_neighbors : int or None, default MAX_NEIGHBORS (64)
        Each frame keeps its edges to at most this many of its most correlated
        neighbours (the graph is then made symmetric, so a frame may have more);
        None keeps every overlap.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (N, N)
        Symmetric; entry ``(i, j)`` is ``1 - corr(i, j)`` for neighbours (at least
        ``1e-12``: identical frames stay joined), missing otherwise.
    """
    from scipy import sparse

    Y = np.asarray(Y, dtype=float).reshape(len(Y), -1)
    N = Y.shape[0]
    norm = np.linalg.norm(Y, axis=1)
    rows, cols, lengths = [], [], []
    for block in _blocks(N):  # about a million correlations at a time
        C = _correlations(Y, norm, block)
        r = np.arange(C.shape[0])
        C[r, block.start + r] = -np.inf  # a frame is not its own neighbour
        if max_neighbors is not None and max_neighbors < N - 1:
            top = np.argpartition(C, N - max_neighbors, axis=1)[:, N - max_neighbors:]
            keep = np.take_along_axis(C, top, axis=1) > overlap
            i, j = np.nonzero(keep)
            j = top[i, j]
        else:
            i, j = np.nonzero(C > overlap)
        rows.append(block.start + i)
        cols.append(j)
        lengths.append(np.maximum(1.0 - C[i, j], _SHORTEST_EDGE))
    G = sparse.csr_matrix((np.concatenate(lengths), (np.concatenate(rows), np.concatenate(cols))), shape=(N, N))
    # an edge kept by either end; both ends computed the same correlation (up to rounding)
    return G.maximum(G.T).tocsr()


def _join_pieces(G, Y, label):
    """Join the pieces of ``G`` by their most correlated frames, a spanning tree of them (Boruvka).

    Each round links every piece to the most correlated frame outside it, by one edge
    from its best frame (a block of rows of correlations at a time), and the pieces so
    joined become one; the rounds end with one piece, after at most log2 of their
    number. So at most 2 (P - 1) edges are added for P pieces and nothing of size P x P
    is held, where linking every pair of pieces (scikit-learn's rule, the exact path's)
    adds P^2 edges, most of them shortcuts between frames that share nothing.
    """
    from scipy import sparse
    from scipy.sparse.csgraph import connected_components

    N = len(Y)
    norm = np.linalg.norm(Y, axis=1)
    while True:
        n_pieces = int(label.max()) + 1
        if n_pieces == 1:
            return G
        best = np.full(n_pieces, -np.inf)
        best_i, best_j = np.zeros(n_pieces, dtype=int), np.zeros(n_pieces, dtype=int)
        for block in _blocks(N):
            C = _correlations(Y, norm, block)
            own = label[block]
            C[own[:, None] == label[None, :]] = -np.inf  # links leave the piece
            j = np.argmax(C, axis=1)
            value = C[np.arange(len(j)), j]
            # each piece's best row of this block (the first of equals: deterministic)
            by_value = np.argsort(-value, kind="stable")
            pieces, first = np.unique(own[by_value], return_index=True)
            rows = by_value[first]
            better = value[rows] > best[pieces]
            best[pieces[better]] = value[rows[better]]
            best_i[pieces[better]] = block.start + rows[better]
            best_j[pieces[better]] = j[rows[better]]
        links = sparse.csr_matrix((np.maximum(1.0 - best, _SHORTEST_EDGE), (best_i, best_j)), shape=G.shape)
        G = G.maximum(links).maximum(links.T).tocsr()
        _, label = connected_components(G, directed=False)


def landmark_mds(paths, landmarks, n_components):
    """Landmark multidimensional scaling (de Silva and Tenenbaum 2003).

    The landmarks are embedded by classical scaling of the squared distances among
    them, and every point is placed by distance-based triangulation: ``y = -1/2
    L# (delta - mean_delta)``, with ``delta`` its squared distances to the landmarks,
    ``mean_delta`` the landmarks' mean column of them and ``L#`` the pseudo-inverse of
    the landmarks' coordinates. When the squared distances are those of points in
    ``n_components`` dimensions (and the landmarks span them) the result is those
    points up to a rigid motion; a landmark is placed at its own coordinates.

    Parameters
    ----------
    paths : ndarray, shape (L, N)
        Distances from each landmark (row) to every point (column).
    landmarks : ndarray of int, shape (L,)
        The column of each landmark.
    n_components : int
        Embedding dimension.

    Returns
    -------
    ndarray, shape (N, n_components)
        The coordinates (not centred over the points; centred over the landmarks).

    Raises
    ------
    ValueError
        The landmarks' scaled squared distances have no positive eigenvalue (they are
        all in one place). A direction they do not span (eigenvalue below ``1e-12``
        of the largest) is a zero coordinate, as classical scaling gives it.
    """
    D2 = np.asarray(paths, dtype=float) ** 2
    DL = D2[:, landmarks]
    DL = 0.5 * (DL + DL.T)
    L = DL.shape[0]
    H = np.eye(L) - 1.0 / L
    lam, V = np.linalg.eigh(-0.5 * H @ DL @ H)
    lam, V = lam[::-1][:n_components], V[:, ::-1][:, :n_components]
    if lam.size == 0 or lam[0] <= 0:
        raise ValueError(f"n_landmarks: the {L} landmarks' scaled squared distances have no positive "
                         "eigenvalue (the landmarks are all in one place); use more landmarks")
    # a direction the landmarks do not span (a path graph is a line) is a zero coordinate,
    # as classical scaling gives it, not a division by a round-off eigenvalue
    live = lam > 1e-12 * lam[0]
    pinv = np.where(live, V / np.sqrt(np.where(live, lam, 1.0)), 0.0)  # (L, k): the transposed pseudo-inverse
    return -0.5 * (D2 - DL.mean(axis=1, keepdims=True)).T @ pinv


def _landmarks(G, n_landmarks):
    """Max-min landmarks and their paths: each the frame farthest along ``G`` from those before.

    The first is the frame farthest from frame 0. Returns ``(landmarks, paths)``,
    ``paths`` of shape ``(n_landmarks, N)``.
    """
    from scipy.sparse.csgraph import dijkstra

    N = G.shape[0]
    paths = np.empty((n_landmarks, N))
    nearest = dijkstra(G, indices=0)
    landmarks = np.empty(n_landmarks, dtype=int)
    for k in range(n_landmarks):
        landmarks[k] = int(np.argmax(nearest))
        paths[k] = dijkstra(G, indices=landmarks[k])
        nearest = np.minimum(nearest, paths[k]) if k else paths[k]
    return landmarks, paths


def _exact(Y, n_components, overlap, verbose):
    """Isomap over the dense overlap graph (scikit-learn's, dense eigendecomposition)."""
    from scipy.sparse.csgraph import connected_components
    from sklearn.manifold import Isomap

    t0 = time.perf_counter()
    corr = _correlations(Y, np.linalg.norm(Y, axis=1), slice(None))  # every pair at once: the dense graph
    distance = np.clip(1.0 - corr, 0.0, None)
    np.fill_diagonal(distance, 0.0)
    _, label = connected_components(corr > overlap, directed=False)
    n_pieces = _warn_pieces(label, overlap)
    _say(verbose, f"overlap graph of {len(Y)} frames (dense), {n_pieces} piece(s): {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        # the pieces were named above, in the data's terms
        warnings.filterwarnings("ignore", message=".*connected components.*", category=UserWarning)
        # scikit-learn's graph completion writes into a CSR matrix: its cost, not ours to report
        warnings.filterwarnings("ignore", message=".*sparsity structure.*")
        E = Isomap(n_neighbors=None, radius=1.0 - overlap, metric="precomputed", n_components=n_components,
                   eigen_solver="dense").fit_transform(distance)
    _say(verbose, f"all shortest paths and their classical scaling: {time.perf_counter() - t0:.1f} s")
    return E


def _landmark(Y, n_components, overlap, n_landmarks, max_neighbors, verbose):
    """Landmark Isomap over the sparse overlap graph."""
    from scipy.sparse.csgraph import connected_components

    t0 = time.perf_counter()
    # identical frames (a scene at rest, blank frames) are one point of the manifold,
    # embedded once: more copies of a frame than max_neighbors would fill each copy's
    # neighbours with its twins and cut the graph. Kept in the order they first occur,
    # so frames without copies are embedded as they are
    first, of_frame = _distinct(Y)
    if len(first) < 2:
        raise ValueError(f"the frames are {len(Y)} copies of one frame: there is nothing to embed")
    if len(first) < len(Y):
        Y = Y[first]
    G = overlap_graph(Y, overlap, max_neighbors)
    _, label = connected_components(G, directed=False)
    extra = "" if max_neighbors is None else f", each frame's {max_neighbors} most correlated"
    n_pieces = _warn_pieces(label[of_frame], overlap, extra)
    if n_pieces > 1:
        G = _join_pieces(G, Y, label)
    _say(verbose, f"overlap graph of {len(of_frame)} frames ({len(Y)} distinct, sparse), {G.nnz} edges, "
                  f"{n_pieces} piece(s): {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    landmarks, paths = _landmarks(G, min(n_landmarks, len(Y)))
    _say(verbose, f"shortest paths from {len(landmarks)} landmarks: {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    E = landmark_mds(paths, landmarks, n_components)
    _say(verbose, f"landmark scaling and triangulation: {time.perf_counter() - t0:.1f} s")
    return E[of_frame]


def manifold_embedding(Y, n_components, overlap=OVERLAP, *, method="auto", n_landmarks=N_LANDMARKS,
                       max_neighbors=MAX_NEIGHBORS, verbose=0):
    """Embed frames by Isomap over the graph of the frames that overlap.

    Two frames are neighbours when their normalised correlation (of the frames as
    given, not centred) exceeds ``overlap``, and the length of their edge is one minus
    it; the embedding is the classical scaling of the graph's shortest paths (see the
    module's notes for why the overlaps, and not Euclidean nearest neighbours).

    Parameters
    ----------
    Y : ndarray, shape (N, M)
        Frames (flattened) or outputs in rows, of every training record; their order
        does not matter (apart from the choice of the landmarks, which starts from the
        frame farthest from the first).
    n_components : int
        Embedding dimension (the feature dimension).
    overlap : float, default OVERLAP (0.1)
        Smallest normalised correlation of two neighbours, in [0, 1).
    method : {"auto", "exact", "landmark"}, default "auto"
        ``"exact"``: every pair's shortest path (scikit-learn's
        :class:`~sklearn.manifold.Isomap`, dense); ``"landmark"``: the sparse graph
        and the paths from ``n_landmarks`` landmarks (de Silva and Tenenbaum 2003);
        ``"auto"``: exact up to :data:`EXACT_MAX_FRAMES` frames, landmark above.
    n_landmarks : int, default N_LANDMARKS (300)
        Landmarks of the landmark method (all frames when there are fewer), at least
        ``n_components + 1``.
    max_neighbors : int or None, default MAX_NEIGHBORS (64)
        The landmark method's graph keeps each frame's edges to at most this many of
        its most correlated neighbours (:func:`overlap_graph`); None keeps every
        overlap. The exact method keeps every overlap.
    verbose : int, default 0
        Above 0, one line per step (the graph, the shortest paths, the embedding)
        with its time.

    Returns
    -------
    ndarray, shape (N, n_components)
        The embedding, centred, each coordinate signed so that its largest entry is
        positive, and scaled by one factor (its distances are the graph's) so that its
        largest entry is :data:`EMBEDDING_SCALE`.

    Raises
    ------
    ValueError
        ``method`` is not one of :data:`METHODS`, ``overlap`` is outside [0, 1),
        ``n_landmarks`` is below ``n_components + 1``, ``max_neighbors`` below 1, or
        the landmarks are all in one place.
    TypeError
        ``n_components``, ``n_landmarks``, ``max_neighbors`` or ``verbose`` is not an
        int.

    Warns
    -----
    DataWarning
        The graph is in several pieces (frames without any neighbour, or tracks that
        never overlap). They are joined by Isomap's own rule, which links every two
        pieces at their most correlated frames: pieces whose frames never overlap are
        then placed arbitrarily against each other, so the warning names how many
        pieces there are and how large.

    Notes
    -----
    Time and memory. Exact: ``N x N`` matrices (about 50 N^2 bytes at the peak: 50 MB
    for 1000 frames, 200 MB for 2000) and an ``O(N^3)`` eigendecomposition; the dense
    solver is used because ARPACK's random start would make the embedding depend on
    it. Landmark: the correlations are computed a block of rows at a time (about a
    million at once), and what is kept is the graph (at most ``2 N max_neighbors``
    edges), the ``L x N`` paths and an ``L x L`` eigendecomposition; the time is
    ``O(N^2 M)`` for the correlations and ``L`` shortest-path searches on the graph.
    ``benchmarks/bench_isomap.py`` measures both. A blank frame overlaps nothing.

    With ``n_landmarks`` at least ``N`` (and ``max_neighbors=None``) the landmark
    method is the exact one: a landmark's triangulation is its own classical-scaling
    coordinate. With fewer, the landmarks' scaling is of their paths only; where the
    squared paths are those of points in ``n_components`` dimensions, it is still
    exact.
    """
    check_choice(method, "method", METHODS)
    n_components = check_int(n_components, "n_components", 1)
    n_landmarks = check_int(n_landmarks, "n_landmarks", 1)
    max_neighbors = check_int(max_neighbors, "max_neighbors", 1, allow_none=True)
    verbose = check_int(verbose, "verbose", 0)
    overlap = check_positive(overlap, "overlap", allow_zero=True)
    if overlap >= 1:
        raise ValueError(f"overlap must be in [0, 1) (a correlation), got {overlap!r}")
    if n_landmarks < n_components + 1:
        raise ValueError(f"n_landmarks must be at least n_components + 1 = {n_components + 1} (landmarks "
                         f"spanning {n_components} dimensions), got {n_landmarks}")
    Y = np.asarray(Y, dtype=float).reshape(len(Y), -1)
    if method == "exact" or (method == "auto" and len(Y) <= EXACT_MAX_FRAMES):
        E = _exact(Y, n_components, overlap, verbose)
    else:
        E = _landmark(Y, n_components, overlap, n_landmarks, max_neighbors, verbose)
    return _finish(E)
