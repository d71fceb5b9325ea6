"""Blending of neighbouring library chains and the build-time compatibility of grid edges.

Pure numerics (no I/O): :func:`blend_chains` is the one implementation of the
lookup rule (weighted sum of the cells' chains, moved to the query's exact
target by Property 2 with the acceleration difference left out);
:func:`edge_compatibility` decides, when a library is built, along which grid
edges blended chains stay reachable segment by segment.
"""

from __future__ import annotations

import functools

import numpy as np

from . import _ruckig
from .dynamics import terminal_state, transition_matrix
from .libspec import CellStatus, LibrarySpec

__all__ = ["BLEND_CHECK_WEIGHTS", "blend_chains", "edge_compatibility", "finish_blend", "shift_matrix"]

#: Blend weights at which an edge's chains are checked for reachability.
BLEND_CHECK_WEIGHTS = (0.25, 0.5, 0.75)


@functools.lru_cache(maxsize=16)
def shift_matrix(n1: int, T: float) -> np.ndarray:
    """``M`` of shape ``(n1 * 9, 9)``: row block ``k`` is ``exp(-A k T)`` with its acceleration columns zeroed.

    ``M x`` moves a chain's waypoints by Property 2 for a target change ``x``
    with the acceleration difference left out (``[dp, dv, 0]``).  Read-only, cached.
    """
    m = np.stack([transition_matrix(-k * T) for k in range(n1)])
    m[:, :, 6:9] = 0.0
    out = m.reshape(n1 * 9, 9)
    out.flags.writeable = False
    return out


def blend_chains(
    chains: np.ndarray, targets: np.ndarray, weights: np.ndarray, new_target: np.ndarray, T: float
) -> np.ndarray:
    """Blend chains with weights and move the blend to ``new_target`` (Property 2).

    Parameters
    ----------
    chains : (m, N+1, 9)
        Chains of the cells, each at its canonical target ``targets[i]``.
    targets : (m, 9)
    weights : (m,)
        Non-negative, summing to 1.
    new_target : (9,)
        The exact target of the query.
    T : s
        Segment time.

    Returns
    -------
    (N+1, 9) ndarray
        ``sum_i w_i chains[i]``, with waypoint ``k`` moved by
        ``exp(-A k T) [dp, dv, 0]`` where ``(dp, dv)`` is ``new_target`` minus
        the blended target; row 0 is ``new_target`` (its acceleration too).

    Notes
    -----
    Equivalently ``sum_i w_i (chains[i] - M targets[i]) + M new_target`` with
    ``M`` the linear map above; :class:`Library` stores ``chains[i] - M
    targets[i]`` per cell so that a query is one weighted sum and one
    matrix-vector product.
    """
    m, n1, _ = chains.shape
    shift = shift_matrix(n1, T)
    anchored = chains.reshape(m, -1) - targets @ shift.T
    return finish_blend(weights @ anchored, shift, new_target, n1)


def finish_blend(blended_anchored: np.ndarray, shift: np.ndarray, new_target: np.ndarray, n1: int) -> np.ndarray:
    """``(blended_anchored + shift @ new_target)`` as ``(n1, 9)`` with row 0 set to ``new_target``.

    ``blended_anchored`` is ``sum_i w_i (chains[i] - M targets[i])`` flattened, shape ``(n1 * 9,)``.
    """
    out = (blended_anchored + shift @ new_target).reshape(n1, 9)
    out[0] = new_target
    return out


def edge_compatibility(spec: LibrarySpec, lodw: np.ndarray, target: np.ndarray,
                       status: np.ndarray) -> dict[str, np.ndarray]:
    """Which grid edges may be blended at query time.

    An edge (two neighbouring cells along one axis) is compatible when both
    cells are valid and, at each of :data:`BLEND_CHECK_WEIGHTS`, the chain
    :func:`blend_chains` makes for the intermediate surface
    is reachable segment by segment (ruckig oracle, ground included).

    Parameters
    ----------
    spec : LibrarySpec
        Grid, scan (``T``, eq. 1 parameters) and limits of the library.
    lodw : (*G, N+1, 9)
    target : (*G, 9)
    status : (*G,)

    Returns
    -------
    dict of axis -> uint8 array
        Grid shape with that axis one shorter.
    """
    T = spec.scan.segment_time
    coords = [getattr(spec, a) for a in spec.axes]
    valid = status == CellStatus.VALID

    def reachable_blend(lo: tuple[int, ...], hi: tuple[int, ...], ax: int, w: float) -> bool:
        point = [c[i] for c, i in zip(coords, lo, strict=True)]
        point[ax] = (1.0 - w) * coords[ax][lo[ax]] + w * coords[ax][hi[ax]]
        speed = point[2] if len(point) > 2 else None
        new_target = terminal_state([0.0, 0.0, point[0]], spec.canonical_velocity(speed), point[1], spec.scan)
        chain = blend_chains(np.stack([lodw[lo], lodw[hi]]), np.stack([target[lo], target[hi]]),
                             np.array([1.0 - w, w]), new_target, T)
        return all(_ruckig.state_reachable(chain[k], chain[k - 1], T, spec.limits) for k in range(1, chain.shape[0]))

    out = {}
    for ax, name in enumerate(spec.axes):
        shape = list(spec.shape)
        shape[ax] -= 1
        comp = np.zeros(shape, dtype=np.uint8)
        for lo in np.ndindex(*shape):
            hi = lo[:ax] + (lo[ax] + 1,) + lo[ax + 1:]
            comp[lo] = bool(valid[lo] and valid[hi]) and all(
                reachable_blend(lo, hi, ax, w) for w in BLEND_CHECK_WEIGHTS
            )
        out[name] = comp
    return out
