"""Eq. 12 selection: optimality against brute force, both solvers, the two costs, errors."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from torchrl_dicurl.curriculum import (
    NETWORKX_COST_LEVELS,
    distance_cost,
    hgg_cost,
    min_cost_matching,
    select_curriculum_goals,
    spread_cost,
)

SHAPES = [(3, 3), (5, 3), (3, 5), (6, 2), (1, 4), (4, 1)]


def brute_force_min_cost(cost: np.ndarray) -> float:
    """Cheapest matching of min(M, K) pairs by enumerating every injective assignment."""
    m, k = cost.shape
    if m >= k:
        return min(sum(cost[rows[j], j] for j in range(k)) for rows in itertools.permutations(range(m), k))
    return min(sum(cost[i, cols[i]] for i in range(m)) for cols in itertools.permutations(range(k), m))


def reference_costs(candidates: np.ndarray, desired: np.ndarray, cost: str) -> np.ndarray:
    """The two edge costs written out with loops, independently of the library."""
    m, k = len(candidates), len(desired)
    out = np.empty((m, k))
    for i in range(m):
        for j in range(k):
            if cost == "spread":
                out[i, j] = -np.std(candidates[i], axis=0).sum()
            else:
                out[i, j] = np.linalg.norm(candidates[i] - desired[j], axis=-1).min()
    return out


def random_instance(seed: int, m: int, k: int, t: int = 4, d: int = 2):
    gen = torch.Generator().manual_seed(seed)
    # spread the candidate sets' scales so that the spread cost has no ties
    scale = torch.rand(m, 1, 1, generator=gen) * 3 + 0.1
    candidates = torch.randn(m, t, d, generator=gen, dtype=torch.float64) * scale
    desired = torch.randn(k, d, generator=gen, dtype=torch.float64) * 2
    return candidates, desired


@pytest.mark.parametrize("cost", ["spread", "distance"])
@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("solver", ["assignment", "networkx"])
def test_selection_matches_brute_force(cost, shape, solver):
    for seed in range(3):
        candidates, desired = random_instance(seed, *shape)
        ref_cost = reference_costs(candidates.numpy(), desired.numpy(), cost)
        res = select_curriculum_goals(candidates, desired, cost=cost, solver=solver)
        assert len(res.goals) == min(shape)
        tol = 1e-9 if solver == "assignment" else min(shape) * np.ptp(ref_cost) / NETWORKX_COST_LEVELS + 1e-9
        assert res.total_cost == pytest.approx(brute_force_min_cost(ref_cost), abs=tol)
        # the reported total is the cost of the reported pairs
        pairs_cost = ref_cost[res.candidate_index.numpy(), res.desired_index.numpy()].sum()
        assert res.total_cost == pytest.approx(pairs_cost, abs=1e-9)
        assert len(set(res.candidate_index.tolist())) == len(res.candidate_index)
        assert len(set(res.desired_index.tolist())) == len(res.desired_index)


@pytest.mark.parametrize("cost", ["spread", "distance"])
def test_selected_goal_is_candidate_goal_nearest_its_desired_goal(cost):
    candidates, desired = random_instance(7, 6, 4, t=10)
    res = select_curriculum_goals(candidates, desired, cost=cost)
    for goal, i, j in zip(res.goals, res.candidate_index, res.desired_index):
        dists = (candidates[i] - desired[j]).norm(dim=-1)
        torch.testing.assert_close(goal, candidates[i, dists.argmin()])


def test_cost_functions_match_reference():
    candidates, desired = random_instance(3, 5, 4, t=6, d=3)
    for name, fn in (("spread", spread_cost), ("distance", distance_cost)):
        ref = reference_costs(candidates.numpy(), desired.numpy(), name)
        np.testing.assert_allclose(fn(candidates, desired).numpy(), ref, atol=1e-10)


def test_spread_cost_keeps_the_most_spread_candidates():
    # candidate i's goals spread with std i along x: the matching keeps the K widest
    t = torch.linspace(-1, 1, 11, dtype=torch.float64)
    candidates = torch.stack([torch.stack([s * t, torch.zeros_like(t)], -1) for s in [0.5, 3.0, 1.0, 2.0, 0.1]])
    res = select_curriculum_goals(candidates, torch.zeros(2, 2, dtype=torch.float64), cost="spread")
    assert sorted(res.candidate_index.tolist()) == [1, 3]


@pytest.mark.parametrize("shape", [(8, 8), (12, 5), (5, 12), (30, 20)])
def test_networkx_and_assignment_same_optimum(shape):
    gen = torch.Generator().manual_seed(sum(shape))
    for trial in range(3):
        cost = torch.randn(shape, generator=gen, dtype=torch.float64) * 10
        if trial == 2:  # duplicated candidates (rows)
            cost[1::2] = cost[0::2][: cost[1::2].shape[0]]
        a = min_cost_matching(cost, solver="assignment")
        n = min_cost_matching(cost, solver="networkx")
        tol = min(shape) * float(cost.max() - cost.min()) / NETWORKX_COST_LEVELS
        assert len(a.rows) == len(n.rows) == min(shape)
        assert n.total_cost == pytest.approx(a.total_cost, abs=tol)
        assert n.total_cost >= a.total_cost - 1e-9  # assignment is exact
        for res in (a, n):
            assert res.rows.tolist() == sorted(set(res.rows.tolist()))
            assert len(set(res.cols.tolist())) == len(res.cols)


def test_matching_small_exact_and_auto():
    cost = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]])
    for solver in ("auto", "assignment", "networkx"):
        res = min_cost_matching(cost, solver=solver)
        assert res.rows.tolist() == [0, 1, 2]
        assert res.cols.tolist() == [1, 0, 2]
        assert res.total_cost == 5.0


def test_matching_duplicates_and_constant_costs():
    cost = torch.ones(4, 3)  # every matching costs the same; span 0 for networkx
    for solver in ("assignment", "networkx"):
        res = min_cost_matching(cost, solver=solver)
        assert len(res.rows) == 3 and res.total_cost == 3.0


@pytest.mark.parametrize("shape", [(0, 3), (3, 0)])
def test_matching_empty(shape):
    res = min_cost_matching(np.zeros(shape))
    assert len(res.rows) == len(res.cols) == 0 and res.total_cost == 0.0
    assert res.rows.dtype == res.cols.dtype == torch.long  # index tensors, as for a non-empty matching


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
@pytest.mark.parametrize("solver", ["assignment", "networkx"])
def test_matching_rejects_non_finite(bad, solver):
    cost = torch.zeros(3, 2)
    cost[1, 0] = bad
    with pytest.raises(ValueError, match=r"non-finite.*\(1, 0\)"):
        min_cost_matching(cost, solver=solver)


def test_matching_rejects_bad_input():
    with pytest.raises(ValueError, match="2-D"):
        min_cost_matching(torch.zeros(3))
    with pytest.raises(ValueError, match="solver"):
        min_cost_matching(torch.zeros(2, 2), solver="hungarian")


def test_fewer_candidates_than_desired_goals():
    candidates, desired = random_instance(0, 3, 10)
    res = select_curriculum_goals(candidates, desired, cost="distance")
    assert res.goals.shape == (3, 2)
    assert sorted(res.candidate_index.tolist()) == [0, 1, 2]


def test_custom_cost_callable():
    candidates, desired = random_instance(1, 5, 2)

    def prefer_last_two(cands, goals):  # a value-aware cost would plug in the same way
        cost = torch.zeros(len(cands), len(goals), dtype=cands.dtype)
        cost[:3] = 100.0
        return cost + distance_cost(cands, goals)

    res = select_curriculum_goals(candidates, desired, cost=prefer_last_two)
    assert sorted(res.candidate_index.tolist()) == [3, 4]
    with pytest.raises(ValueError, match=r"cost function returned shape \(5,\), expected \(5, 2\)"):
        select_curriculum_goals(candidates, desired, cost=lambda c, g: torch.zeros(5))
    with pytest.raises(ValueError, match="non-finite"):
        select_curriculum_goals(candidates, desired, cost=lambda c, g: torch.full((5, 2), float("nan")))


def test_selection_rejects_bad_input():
    cands, desired = torch.zeros(4, 3, 2), torch.zeros(2, 2)
    with pytest.raises(ValueError, match=r"\(M, T, d\).*\(4, 2\)"):
        select_curriculum_goals(torch.zeros(4, 2), desired)
    with pytest.raises(ValueError, match=r"\(K, d\).*\(2, 2, 1\)"):
        select_curriculum_goals(cands, torch.zeros(2, 2, 1))
    with pytest.raises(ValueError, match="goal dimension mismatch"):
        select_curriculum_goals(cands, torch.zeros(2, 3))
    with pytest.raises(ValueError, match="no goals per candidate"):
        select_curriculum_goals(torch.zeros(4, 0, 2), desired)
    with pytest.raises(ValueError, match="cost must be one of"):
        select_curriculum_goals(cands, desired, cost="wasserstein")
    nan_cands = cands.clone()
    nan_cands[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="candidate_goals holds non-finite"):
        select_curriculum_goals(nan_cands, desired)
    with pytest.raises(ValueError, match="desired_goals holds non-finite"):
        select_curriculum_goals(cands, torch.full((2, 2), float("inf")))


def test_selection_keeps_dtype_and_float32_input():
    candidates, desired = random_instance(2, 6, 3)
    res = select_curriculum_goals(candidates.float(), desired.float())
    assert res.goals.dtype == torch.float32
    assert res.candidate_index.dtype == torch.long


def test_pick_last_takes_the_goal_generated_from_each_matched_trajectorys_last_state():
    torch.manual_seed(0)
    candidates = torch.randn(6, 10, 2)
    desired = torch.tensor([[0.0, 8.0]]).expand(4, 2)
    last = select_curriculum_goals(candidates, desired, pick="last")
    torch.testing.assert_close(last.goals, candidates[last.candidate_index, -1])
    nearest = select_curriculum_goals(candidates, desired, pick="nearest")
    distance = (candidates[nearest.candidate_index] - desired[:1]).norm(dim=-1).min(dim=1).values
    torch.testing.assert_close((nearest.goals - desired).norm(dim=-1), distance)
    with pytest.raises(ValueError, match="pick"):
        select_curriculum_goals(candidates, desired, pick="first")


def test_start_term_matches_each_task_to_the_trajectory_that_starts_where_it_starts():
    # two generated goal sets that reach the same goal, from opposite starts
    candidates = torch.tensor([[[0.0, 0.0], [2.0, 2.0]], [[4.0, 0.0], [2.0, 2.0]]])
    desired = torch.tensor([[2.0, 2.0], [2.0, 2.0]])
    initial = torch.tensor([[4.0, 0.0], [0.0, 0.0]])  # task 0 starts at (4, 0), task 1 at (0, 0)
    res = select_curriculum_goals(candidates, desired, cost="distance", initial_goals=initial, start_weight=3.0)
    assert dict(zip(res.desired_index.tolist(), res.candidate_index.tolist())) == {0: 1, 1: 0}
    torch.testing.assert_close(res.goals, desired)  # the goal at the minimising step
    # with the "distance" cost it is HGG's cost with zero values (the authors' Fetch selection)
    hgg = hgg_cost(candidates, torch.zeros(2, 2), desired, initial, c=3.0).cost
    assert res.total_cost == pytest.approx(brute_force_min_cost(hgg.numpy()))
    with pytest.raises(ValueError, match="needs initial_goals"):
        select_curriculum_goals(candidates, desired, start_weight=3.0)
    with pytest.raises(ValueError, match=r"initial_goals must be \(K, 2\)"):
        select_curriculum_goals(candidates, desired, initial_goals=torch.zeros(2, 3), start_weight=3.0)


def test_hgg_cost_uses_values_and_initial_distance():
    achieved = torch.tensor([[[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]])
    desired, initial = torch.tensor([[2.0, 0.0]]), torch.tensor([[0.0, 0.0]])
    plain = hgg_cost(achieved, torch.zeros(1, 3), desired, initial, max_distance=5.0)
    assert plain.cost.item() == pytest.approx(1.0) and plain.best_step.item() == 2
    # a low value at the last step moves the choice to an earlier, better-valued step
    values = torch.tensor([[0.0, 0.0, -30.0]])  # (1 - 0.98) * 5 / 5 * 30 = 0.6 extra cost
    valued = hgg_cost(achieved, values, desired, initial, max_distance=5.0)
    assert valued.best_step.item() == 1 and valued.cost.item() == pytest.approx(1.5)
    shifted = hgg_cost(achieved, torch.zeros(1, 3), desired, torch.tensor([[0.0, 1.0]]), max_distance=5.0)
    assert shifted.cost.item() == pytest.approx(1.0 + 3.0)  # c = 3 times ||a_0 - a0*||


def test_hgg_cost_is_the_min_over_steps_of_the_value_aware_distance_plus_the_start_term():
    torch.manual_seed(0)
    achieved, values = torch.randn(3, 4, 2), 10 * torch.randn(3, 4)  # M = 3 trajectories, T = 4 steps
    desired, initial = torch.randn(2, 2), torch.randn(2, 2)  # K = 2 tasks
    c, L, gamma, D = 2.0, 4.0, 0.9, 3.0
    res = hgg_cost(achieved, values, desired, initial, c=c, L=L, gamma=gamma, max_distance=D)
    for i, j in itertools.product(range(3), range(2)):
        per_step = [float((achieved[i, t] - desired[j]).norm() - values[i, t] * (1 - gamma) * D / L) for t in range(4)]
        start = float((achieved[i, 0] - initial[j]).norm())
        assert res.cost[i, j].item() == pytest.approx(min(per_step) + c * start, rel=1e-5)
        assert res.best_step[i, j].item() == int(np.argmin(per_step))
    # HGG's constants are the defaults: c = 3, L = 5, gamma = 0.98, D = 1
    defaults = hgg_cost(achieved, values, desired, initial)
    spelled = hgg_cost(achieved, values, desired, initial, c=3.0, L=5.0, gamma=0.98, max_distance=1.0)
    torch.testing.assert_close(defaults.cost, spelled.cost)
