"""Topology checks: is the learned lateral structure a perfectly topology preserving map?

Host-side (NumPy/SciPy) analysis of a trained network. The reference is the *induced
Delaunay graph*: the set of pairs ``{bmu(x), second(x)}`` observed on a dense sample ``x`` of the
data manifold, for the network's final centers. A PTPM (paper §2.1) has exactly these edges.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from dcsjax.network import DCSState, undirected_edges

__all__ = ["compare", "components", "induced_delaunay_edges", "live_units", "undirected_edges"]


def _best_two(state: DCSState, samples: np.ndarray, batch: int = 4096) -> np.ndarray:
    """``[M, 2]`` (bmu, second) unit indices of every sample, in float64."""
    idx = np.flatnonzero(np.asarray(state.active))
    c = np.asarray(state.centers, np.float64)[idx]
    out = []
    samples = np.asarray(samples, np.float64)
    for k in range(0, len(samples), batch):
        x = samples[k : k + batch]
        d2 = ((x[:, None, :] - c[None]) ** 2).sum(-1)
        out.append(idx[np.argsort(d2, axis=1)[:, :2]])
    return np.concatenate(out)


def induced_delaunay_edges(state: DCSState, samples: np.ndarray) -> np.ndarray:
    """Undirected ``[E, 2]`` edges (``i < j``) of the induced Delaunay graph of the active
    centers on ``samples[M, D]``: every observed ``{bmu, second}`` pair."""
    if int(np.sum(np.asarray(state.active))) < 2:
        return np.zeros((0, 2), int)
    return np.unique(np.sort(_best_two(state, samples), axis=1), axis=0)


def live_units(state: DCSState, samples: np.ndarray) -> np.ndarray:
    """Indices of active units that are the bmu of at least one sample (the others are
    "dead": they represent no part of the manifold)."""
    if int(np.sum(np.asarray(state.active))) == 0:
        return np.zeros((0,), int)
    if int(np.sum(np.asarray(state.active))) == 1:
        return np.flatnonzero(np.asarray(state.active))
    return np.unique(_best_two(state, samples)[:, 0])


class TopologyReport(NamedTuple):
    n_units: int
    learned: int  # learned undirected edges
    delaunay: int  # induced Delaunay edges
    common: int
    precision: float  # common / learned
    recall: float  # common / delaunay
    components: int  # connected components of the learned graph over the live units
    dead: int  # active units that win no sample

    def __str__(self) -> str:
        return (
            f"units={self.n_units} learned_edges={self.learned} delaunay_edges={self.delaunay} "
            f"precision={self.precision:.3f} recall={self.recall:.3f} "
            f"components={self.components} dead_units={self.dead}"
        )


def components(state: DCSState, units: np.ndarray | None = None) -> int:
    """Number of connected components of the learned (mutual) graph over ``units`` (default:
    all active units)."""
    idx = np.flatnonzero(np.asarray(state.active)) if units is None else np.asarray(units)
    if idx.size == 0:
        return 0
    pos = {u: k for k, u in enumerate(idx)}
    e = [(i, j) for i, j in undirected_edges(state).tolist() if i in pos and j in pos]
    e = np.asarray(e, int).reshape(-1, 2)
    rows = [pos[i] for i in e[:, 0]]
    cols = [pos[j] for j in e[:, 1]]
    g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(idx.size, idx.size))
    return int(connected_components(g, directed=False)[0])


def compare(state: DCSState, samples: np.ndarray) -> TopologyReport:
    """Compare the learned (mutual) edges with the induced Delaunay graph on ``samples``."""
    live = live_units(state, samples)
    learned = {tuple(e) for e in undirected_edges(state).tolist()}
    delaunay = {tuple(e) for e in induced_delaunay_edges(state, samples).tolist()}
    common = len(learned & delaunay)
    return TopologyReport(
        n_units=int(np.sum(np.asarray(state.active))),
        learned=len(learned),
        delaunay=len(delaunay),
        common=common,
        precision=common / max(len(learned), 1),
        recall=common / max(len(delaunay), 1),
        components=components(state, live),
        dead=int(np.sum(np.asarray(state.active))) - len(live),
    )
