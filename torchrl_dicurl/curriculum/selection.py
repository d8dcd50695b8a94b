"""Curriculum-goal selection by bipartite min-cost max-flow (paper Eq. 12).

The diffusion model turns each stored trajectory's states into a *set* of generated goals
(one per state). Eq. 12 picks, among those candidate sets, the ones to train on next by
matching them to desired goals on a bipartite graph::

    source --1--> candidate i --1, w_ij--> desired goal j --1--> sink

with unit capacities, so a maximum flow matches ``min(M, K)`` pairs and the minimum-cost
maximum flow is the optimal assignment.

Two edge costs are provided:

* ``"spread"`` (the paper's Eq. 12 and the authors' default): ``w_ij = -sum_d std_t(g_itd)``,
  the negative spread of candidate ``i``'s generated goals (population std, as the ``/N``
  in Eq. 12). It does not depend on ``j``, as in the authors' code: the matching then keeps
  the ``K`` candidate sets that spread the most.
* ``"distance"`` (HGG's option without its value term): ``w_ij = min_t ||g_it - g_j||``.

A callable ``cost(candidate_goals, desired_goals) -> (M, K)`` may be given instead.
HGG's value-aware cost, which also needs values and initial goals, is :func:`hgg_cost`;
:class:`~torchrl_dicurl.curriculum.HGGGoalProposer` matches with it through
:func:`min_cost_matching`.

Reading of Eq. 12 used here: the curriculum goal for a matched pair ``(i, j)`` is the goal
of candidate set ``i`` nearest to desired goal ``j``. Eq. 12 selects trajectories, but the
policy needs one goal per episode; nearest-to-the-matched-desired-goal is how HGG (whose
selection the authors build on) turns a matched trajectory into a goal. Under ``"spread"``
every pairing of the kept candidates costs the same, so ``j`` is whichever desired goal the
solver paired with ``i``.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from typing import NamedTuple

import networkx as nx
import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

logger = logging.getLogger(__name__)

#: The networkx solver needs integer edge weights. Costs are shifted to start at 0 and
#: scaled so that the cost range ``span = max - min`` spans this many integer levels. The
#: matching found is then optimal up to ``min(M, K) * span / NETWORKX_COST_LEVELS`` in total
#: true cost (each rounded weight is off by at most half a level).
NETWORKX_COST_LEVELS = 1_000_000

CostFn = Callable[[Tensor, Tensor], Tensor]

_SOLVERS = ("auto", "assignment", "networkx")


class MatchingResult(NamedTuple):
    """A min-cost maximum matching between rows (candidates) and columns (desired goals).

    Attributes:
        rows: matched row indices, ``(m,)`` int64, ascending, ``m = min(M, K)``.
        cols: the column matched to each row, ``(m,)`` int64.
        total_cost: sum of the original (unrounded) costs of the matched edges.

    Examples:
        >>> import torch
        >>> rows, cols, total = min_cost_matching(torch.tensor([[0.0, 1.0], [1.0, 0.0]]))
        >>> rows.tolist(), cols.tolist(), total
        ([0, 1], [0, 1], 0.0)
    """

    rows: Tensor
    cols: Tensor
    total_cost: float


class SelectionResult(NamedTuple):
    """Curriculum goals chosen by :func:`select_curriculum_goals` (Eq. 12).

    Attributes:
        goals: the selected curriculum goals, ``(m, d)``, ``m = min(M, K)``.
        candidate_index: which candidate set (trajectory) each goal comes from, ``(m,)``.
        desired_index: the desired goal each candidate set was matched to, ``(m,)``.
        total_cost: total edge cost of the matching.

    Examples:
        >>> import torch
        >>> cands = torch.tensor([[[0.0, 0.0], [1.0, 1.0]], [[5.0, 5.0], [9.0, 9.0]]])
        >>> res = select_curriculum_goals(cands, torch.tensor([[8.0, 8.0]]), cost="distance")
        >>> res.goals, res.candidate_index.tolist(), res.desired_index.tolist()
        (tensor([[9., 9.]]), [1], [0])
    """

    goals: Tensor
    candidate_index: Tensor
    desired_index: Tensor
    total_cost: float


def min_cost_matching(cost: Tensor | np.ndarray, solver: str = "auto") -> MatchingResult:
    """Minimum-cost maximum matching on a complete bipartite graph (the flow of Eq. 12).

    Solves min-cost max-flow on ``source -> M rows -> K columns -> sink`` with unit
    capacities: exactly ``min(M, K)`` edges are matched and their total cost is minimal.
    Duplicated rows (identical candidates) are fine.

    Args:
        cost: edge costs ``(M, K)``; all entries must be finite.
        solver: ``"networkx"`` runs :func:`networkx.max_flow_min_cost` on the flow graph
            (weights rounded to integers, see :data:`NETWORKX_COST_LEVELS`);
            ``"assignment"`` runs :func:`scipy.optimize.linear_sum_assignment`, the dense
            special case of the same problem (rectangular allowed); ``"auto"`` picks
            ``"assignment"``, since the graph is always dense and complete here.

    Returns:
        A :class:`MatchingResult` with rows in ascending order.

    Raises:
        ValueError: ``cost`` is not 2-D, holds NaN or inf, or ``solver`` is unknown.

    Examples:
        >>> import torch
        >>> cost = torch.tensor([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0]])
        >>> res = min_cost_matching(cost)
        >>> res.rows.tolist(), res.cols.tolist(), res.total_cost
        ([0, 1], [1, 0], 3.0)
        >>> min_cost_matching(cost, solver="networkx").total_cost
        3.0
    """
    cost_np = _as_cost_array(cost)
    if solver not in _SOLVERS:
        raise ValueError(f"solver must be one of {_SOLVERS}, got {solver!r}.")
    m, k = cost_np.shape
    if m == 0 or k == 0:
        empty = torch.zeros(0, dtype=torch.long)
        return MatchingResult(empty, empty.clone(), 0.0)
    if solver == "networkx":
        rows, cols = _networkx_matching(cost_np)
    else:
        rows, cols = linear_sum_assignment(cost_np)
    order = np.argsort(rows, kind="stable")
    rows, cols = rows[order], cols[order]
    total = float(cost_np[rows, cols].sum())
    return MatchingResult(
        torch.as_tensor(rows, dtype=torch.long), torch.as_tensor(cols, dtype=torch.long), total
    )


def _as_cost_array(cost: Tensor | np.ndarray) -> np.ndarray:
    if isinstance(cost, Tensor):
        cost = cost.detach().to("cpu", torch.float64).numpy()
    cost_np = np.asarray(cost, dtype=np.float64)
    if cost_np.ndim != 2:
        raise ValueError(f"cost must be a 2-D (M, K) matrix, got shape {tuple(cost_np.shape)}.")
    bad = ~np.isfinite(cost_np)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(
            f"cost holds {int(bad.sum())} non-finite entries (NaN or inf), first at "
            f"({i}, {j}) = {cost_np[i, j]}; every candidate/desired-goal edge needs a finite cost."
        )
    return cost_np


def _networkx_matching(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min-cost max-flow on the explicit flow graph of Eq. 12."""
    m, k = cost.shape
    # Shift to non-negative and scale to integers: every max flow uses exactly min(M, K)
    # edges, so a constant shift does not change which matching is optimal.
    span = float(cost.max() - cost.min())
    scale = NETWORKX_COST_LEVELS / span if span > 0 else 0.0
    weights = np.rint((cost - cost.min()) * scale).astype(np.int64)
    graph = nx.DiGraph()
    graph.add_edges_from((("s", ("c", i)) for i in range(m)), capacity=1, weight=0)
    graph.add_edges_from(((("d", j), "t") for j in range(k)), capacity=1, weight=0)
    graph.add_edges_from(
        (("c", i), ("d", j), {"capacity": 1, "weight": int(weights[i, j])})
        for i in range(m)
        for j in range(k)
    )
    flow = nx.max_flow_min_cost(graph, "s", "t")
    pairs = [
        (i, j)
        for i in range(m)
        for (_, j), units in flow[("c", i)].items()
        if units > 0
    ]
    rows, cols = zip(*pairs) if pairs else ((), ())
    return np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)


def spread_cost(candidate_goals: Tensor, desired_goals: Tensor) -> Tensor:
    """Eq. 12's edge cost: minus the spread of each candidate's generated goals.

    ``w_ij = -sum_d sqrt(mean_t (g_itd - mean_t g_itd)^2)``, the same for every desired goal
    ``j`` (as in the authors' code). Minimising it keeps the candidate sets that spread the
    most.

    Args:
        candidate_goals: ``(M, T, d)`` generated goals, one set of ``T`` per trajectory.
        desired_goals: ``(K, d)`` desired goals (only ``K`` is used).

    Returns:
        ``(M, K)`` costs.

    Examples:
        >>> import torch
        >>> cands = torch.tensor([[[0.0, 0.0], [2.0, 0.0]], [[1.0, 1.0], [1.0, 1.0]]])
        >>> spread_cost(cands, torch.zeros(3, 2))
        tensor([[-1., -1., -1.],
                [-0., -0., -0.]])
    """
    spread = candidate_goals.std(dim=1, correction=0).sum(-1)
    return (-spread).unsqueeze(-1).expand(-1, desired_goals.shape[0])


def distance_cost(candidate_goals: Tensor, desired_goals: Tensor) -> Tensor:
    """HGG's distance term: ``w_ij = min_t ||g_it - g_j||``.

    Args:
        candidate_goals: ``(M, T, d)`` generated goals.
        desired_goals: ``(K, d)`` desired goals.

    Returns:
        ``(M, K)`` costs.

    Examples:
        >>> import torch
        >>> cands = torch.tensor([[[0.0, 0.0], [3.0, 4.0]]])
        >>> distance_cost(cands, torch.tensor([[3.0, 0.0], [3.0, 5.0]]))
        tensor([[3., 1.]])
    """
    return _goal_distances(candidate_goals, desired_goals).amin(dim=1)


def _goal_distances(candidate_goals: Tensor, desired_goals: Tensor) -> Tensor:
    """``(M, T, K)`` Euclidean distances between every generated goal and desired goal."""
    m = candidate_goals.shape[0]
    return torch.cdist(candidate_goals, desired_goals.unsqueeze(0).expand(m, -1, -1))


def start_distance(goal_sets: Tensor, initial_goals: Tensor) -> Tensor:
    """HGG's initial-state term: ``||a_i0 - a0*_j||`` between each set's first goal and each task's start.

    Args:
        goal_sets: ``(M, T, d)`` achieved or generated goals of ``M`` trajectories.
        initial_goals: ``(K, d)`` initial achieved goals of ``K`` tasks.

    Returns:
        ``(M, K)`` distances.

    Examples:
        >>> import torch
        >>> start_distance(torch.tensor([[[0.0, 0.0], [5.0, 5.0]]]), torch.tensor([[3.0, 4.0]]))
        tensor([[5.]])
    """
    if initial_goals.ndim != 2 or initial_goals.shape[-1] != goal_sets.shape[-1]:
        raise ValueError(
            f"initial_goals must be (K, {goal_sets.shape[-1]}), got shape {tuple(initial_goals.shape)}."
        )
    return torch.cdist(goal_sets[:, 0], initial_goals.to(goal_sets))


class HGGCost(NamedTuple):
    """HGG's matching costs and, per edge, the time step whose achieved goal it uses.

    Attributes:
        cost: ``(M, K)`` edge costs.
        best_step: ``(M, K)`` the ``t`` minimising the per-step cost of each edge.
    """

    cost: Tensor
    best_step: Tensor


def hgg_cost(
    achieved_goals: Tensor,
    values: Tensor,
    desired_goals: Tensor,
    initial_goals: Tensor,
    *,
    c: float = 3.0,
    L: float = 5.0,
    gamma: float = 0.98,
    max_distance: float = 1.0,
) -> HGGCost:
    """HGG's value-aware matching cost (Ren et al., 2019), per trajectory and desired goal.

    ``w_ij = min_t [ ||a_it - g*_j|| - V_it (1 - gamma) D / L ] + c ||a_i0 - a0*_j||``

    where ``a_it`` is trajectory ``i``'s achieved goal at step ``t``, ``V_it`` the agent's
    value of reaching ``a_it`` from that trajectory's initial state, ``g*_j`` a desired goal
    and ``a0*_j`` the initial achieved goal of the same task; ``D`` is the largest initial
    distance between achieved and desired goals.

    Args:
        achieved_goals: ``(M, T, d)``.
        values: ``(M, T)``.
        desired_goals: ``(K, d)``.
        initial_goals: ``(K, d)``.
        c: weight of the initial-state distance (HGG: 3).
        L: Lipschitz constant of the value term (HGG: 5).
        gamma: the agent's discount.
        max_distance: ``D``.

    Returns:
        An :class:`HGGCost`.

    Examples:
        >>> import torch
        >>> achieved = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]])  # one trajectory, 2 steps
        >>> res = hgg_cost(achieved, torch.zeros(1, 2), torch.tensor([[2.0, 0.0]]),
        ...                torch.tensor([[0.0, 1.0]]))
        >>> res.cost, res.best_step  # 1 (step 1 is 1 from the goal) + 3 * 1 (start offset)
        (tensor([[4.]]), tensor([[1]]))
    """
    if values.shape != achieved_goals.shape[:2]:
        raise ValueError(
            f"values must be (M, T) = {tuple(achieved_goals.shape[:2])}, got {tuple(values.shape)}."
        )
    if initial_goals.shape != desired_goals.shape:
        raise ValueError(
            f"initial_goals {tuple(initial_goals.shape)} must match desired_goals {tuple(desired_goals.shape)}."
        )
    _check_goal_sets(achieved_goals, desired_goals)
    per_step = _goal_distances(achieved_goals, desired_goals) - (
        values.unsqueeze(-1) * (1.0 - gamma) * max_distance / L
    )
    best, best_step = per_step.min(dim=1)
    return HGGCost(best + c * start_distance(achieved_goals, initial_goals), best_step)


_COSTS: dict[str, CostFn] = {"spread": spread_cost, "distance": distance_cost}

PICKS = ("nearest", "last")
"""Which goal of a matched candidate set becomes a curriculum goal; see
:func:`select_curriculum_goals`."""


def select_curriculum_goals(
    candidate_goals: Tensor,
    desired_goals: Tensor,
    *,
    cost: str | CostFn = "spread",
    solver: str = "auto",
    pick: str = "nearest",
    initial_goals: Tensor | None = None,
    start_weight: float = 0.0,
) -> SelectionResult:
    """Select curriculum goals from generated candidate sets (paper Eq. 12).

    Builds the ``(M, K)`` edge costs between candidate sets and desired goals (plus, with
    ``start_weight > 0``, HGG's ``start_weight * ||g_i0 - a0*_j||`` to each task's initial
    achieved goal: the authors' Fetch code, where the object's start varies), solves the
    min-cost max-flow with :func:`min_cost_matching`, and returns, for each matched pair
    ``(i, j)``, one goal of candidate set ``i``: with ``pick="nearest"`` the one nearest to
    desired goal ``j``; with ``pick="last"`` the last one, generated from the trajectory's
    last state (the authors' code). Nearest-to-the-goal in straight line pulls the
    curriculum against walls that separate it from the goal; the last goal follows where
    trajectories end.

    With fewer candidate sets than desired goals (``M < K``) every candidate set is
    matched and ``M`` goals are returned; otherwise ``K``.

    Args:
        candidate_goals: ``(M, T, d)``; row ``i`` holds the ``T`` goals the diffusion model
            generated from trajectory ``i``'s states.
        desired_goals: ``(K, d)`` samples of the desired-goal distribution.
        cost: ``"spread"`` (Eq. 12, authors' default), ``"distance"`` (HGG's
            ``min_t ||g_it - g_j||``), or a callable
            ``(candidate_goals, desired_goals) -> (M, K)`` returning finite costs.
        solver: see :func:`min_cost_matching`.
        pick: ``"nearest"`` or ``"last"`` (see above). With the ``"distance"`` cost,
            ``"nearest"`` is the goal at the step that minimises the edge cost, as HGG's.
        initial_goals: ``(K, d)`` initial achieved goals of the tasks ``desired_goals``
            belong to; needed when ``start_weight > 0``.
        start_weight: weight ``c`` of the initial-state term (HGG and the authors' Fetch
            code: 3). Defaults to 0 (the mazes start from one point).

    Returns:
        A :class:`SelectionResult`; ``goals`` has the dtype and device of
        ``candidate_goals``.

    Raises:
        ValueError: wrong number of dimensions, goal-dimension mismatch, non-finite
            goals or costs, an unknown cost name, or a cost of the wrong shape.

    Examples:
        >>> import torch
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> candidates = torch.randn(8, 20, 2)  # 8 trajectories x 20 generated goals
        >>> desired = torch.tensor([[0.0, 8.0]]).expand(3, 2)
        >>> res = select_curriculum_goals(candidates, desired)
        >>> res.goals.shape, res.candidate_index.shape
        (torch.Size([3, 2]), torch.Size([3]))
        >>> res = select_curriculum_goals(candidates, desired, cost="distance")
        >>> bool((res.goals - desired).norm(dim=-1).max() <= 10.0)
        True
    """
    if pick not in PICKS:
        raise ValueError(f"pick must be one of {PICKS}, got {pick!r}.")
    _check_goal_sets(candidate_goals, desired_goals)
    costs = _edge_costs(candidate_goals, desired_goals, cost)
    if start_weight:
        if initial_goals is None or len(initial_goals) != len(desired_goals):
            raise ValueError(f"start_weight={start_weight} needs initial_goals, one per desired goal.")
        costs = costs + start_weight * start_distance(candidate_goals, initial_goals)
    match = min_cost_matching(costs, solver=solver)
    device = candidate_goals.device
    rows, cols = match.rows.to(device), match.cols.to(device)
    if pick == "last":
        goals = candidate_goals[rows, -1]
    else:
        goals = _nearest_goals(candidate_goals[rows], desired_goals[cols])
    logger.debug("selected %d curriculum goals, total cost %.4f", len(rows), match.total_cost)
    return SelectionResult(goals, rows, cols, match.total_cost)


def _check_goal_sets(candidate_goals: Tensor, desired_goals: Tensor) -> None:
    if candidate_goals.ndim != 3:
        raise ValueError(
            "candidate_goals must be (M, T, d) (trajectories x generated goals x goal dim), "
            f"got shape {tuple(candidate_goals.shape)}."
        )
    if desired_goals.ndim != 2:
        raise ValueError(
            f"desired_goals must be (K, d), got shape {tuple(desired_goals.shape)}."
        )
    if candidate_goals.shape[-1] != desired_goals.shape[-1]:
        raise ValueError(
            f"goal dimension mismatch: candidate_goals {tuple(candidate_goals.shape)} has "
            f"d={candidate_goals.shape[-1]}, desired_goals {tuple(desired_goals.shape)} has "
            f"d={desired_goals.shape[-1]}."
        )
    if candidate_goals.shape[1] == 0:
        raise ValueError(
            f"candidate_goals has no goals per candidate (shape {tuple(candidate_goals.shape)})."
        )
    for name, goals in (("candidate_goals", candidate_goals), ("desired_goals", desired_goals)):
        if not torch.isfinite(goals).all():
            raise ValueError(f"{name} holds non-finite values (NaN or inf).")


def _edge_costs(candidate_goals: Tensor, desired_goals: Tensor, cost: str | CostFn) -> Tensor:
    if isinstance(cost, str):
        if cost not in _COSTS:
            raise ValueError(f"cost must be one of {tuple(_COSTS)} or a callable, got {cost!r}.")
        cost = _COSTS[cost]
    costs = cost(candidate_goals, desired_goals)
    expected = (candidate_goals.shape[0], desired_goals.shape[0])
    if tuple(costs.shape) != expected:
        raise ValueError(f"cost function returned shape {tuple(costs.shape)}, expected {expected}.")
    return costs


def _nearest_goals(candidate_sets: Tensor, targets: Tensor) -> Tensor:
    """For each pair, the goal of ``candidate_sets[p]`` (T, d) nearest to ``targets[p]``."""
    dist = (candidate_sets - targets.unsqueeze(1)).norm(dim=-1)
    nearest = dist.argmin(dim=1)
    return candidate_sets[torch.arange(len(nearest), device=nearest.device), nearest]
