"""The baseline teachers' update rules on synthetic feedback (BASELINES.md section 4)."""
from __future__ import annotations

import pytest
import torch

from torchrl_dicurl.curriculum import (
    ACLGoalProposer,
    ALPGMMGoalProposer,
    CURROTGoalProposer,
    EpisodeFeedback,
    GoalGANGoalProposer,
    GRADIENTGoalProposer,
    OUTPACEGoalProposer,
    PLRGoalProposer,
    VDSGoalProposer,
)
from torchrl_dicurl.curriculum.teachers.vds import EnsembleQ
from torchrl_dicurl.curriculum.teachers.plr import replay_distribution
from torchrl_dicurl.curriculum.teachers.currot import nadaraya_watson
from torchrl_dicurl.curriculum.teachers.gradient import gradient_maze_return
from torchrl_dicurl.curriculum.teachers.outpace import outpace_cost
from torchrl_dicurl.modules import MetaNMLClassifier


def feedback(goals: torch.Tensor, discounted_returns: torch.Tensor, goal_ids: torch.Tensor | None = None) -> EpisodeFeedback:
    """Feedback of ``len(goals)`` finished episodes with the given goals, returns and goal ids."""
    n = len(goals)
    fb = EpisodeFeedback.empty(goal_dim=goals.shape[-1], obs_dim=4)
    return EpisodeFeedback(
        goals=goals, goal_ids=torch.full((n,), -1) if goal_ids is None else goal_ids, task_goals=goals, initial_achieved=goals, final_achieved=goals,
        initial_observations=torch.zeros(n, 4), success=torch.zeros(n, dtype=torch.bool),
        final_success=torch.zeros(n, dtype=torch.bool), returns=discounted_returns,
        discounted_returns=discounted_returns, lengths=torch.full((n,), 10), env_ids=torch.zeros(n, dtype=torch.long),
        batch_size=[n],
    ) if n else fb


def in_progress_square(goals: torch.Tensor) -> torch.Tensor:
    """Where the synthetic learner makes progress: the square [0, 2.5]^2 of the [0, 10]^2 box."""
    return (goals <= 2.5).all(-1)


def drive_alp_gmm(teacher: ALPGMMGoalProposer, episodes: int, progress: bool = True) -> None:
    """Episodes on the teacher's own goals: inside the square the return jumps between -50 and
    0 (large absolute learning progress), elsewhere it is always -50 (none)."""
    for i in range(episodes):
        goal = teacher.propose(torch.zeros(1, 2))
        inside = in_progress_square(goal) & torch.tensor([progress])
        ret = torch.where(inside, torch.tensor(-50.0 * (i % 2)), torch.tensor(-50.0))
        teacher.update(feedback(goal, ret))


def test_alp_gmm_concentrates_where_progress_was_injected():
    torch.manual_seed(0)
    teacher = ALPGMMGoalProposer([0.0, 0.0], [10.0, 10.0], fit_every=100, uniform_prob=0.2)
    drive_alp_gmm(teacher, 100)  # the uniform bootstrap, then the first fit
    assert int(teacher.fits) == 1
    drive_alp_gmm(teacher, 300)
    share = in_progress_square(teacher.propose(torch.zeros(2000, 2))).float().mean()
    assert share > 0.5  # uniform: 1/16 of the box; 0.2 of the draws stay uniform


def test_alp_gmm_without_progress_stays_near_uniform():
    """The rule's point: a learner that learns nothing anywhere gets no preferred region."""
    torch.manual_seed(0)
    teacher = ALPGMMGoalProposer([0.0, 0.0], [10.0, 10.0], fit_every=100)
    drive_alp_gmm(teacher, 400, progress=False)
    share = in_progress_square(teacher.propose(torch.zeros(2000, 2))).float().mean()
    assert share < 0.2


def test_alp_gmm_is_uniform_in_the_box_before_its_first_fit():
    torch.manual_seed(0)
    teacher = ALPGMMGoalProposer([0.0, -1.0], [10.0, 1.0], fit_every=50)
    goals = teacher.propose(torch.zeros(4000, 2))
    assert (goals[:, 0] >= 0).all() and (goals[:, 0] <= 10).all() and (goals[:, 1].abs() <= 1).all()
    assert goals[:, 0].mean() == pytest.approx(5.0, abs=0.2) and goals[:, 0].std() == pytest.approx(2.89, abs=0.1)


def test_alp_gmm_state_dict_round_trip():
    torch.manual_seed(0)
    teacher = ALPGMMGoalProposer([0.0, 0.0], [10.0, 10.0], fit_every=50)
    drive_alp_gmm(teacher, 120)
    again = ALPGMMGoalProposer([0.0, 0.0], [10.0, 10.0], fit_every=50)
    again.load_state_dict(teacher.state_dict())
    torch.manual_seed(3)
    expected = teacher.propose(torch.zeros(64, 2))
    torch.manual_seed(3)
    torch.testing.assert_close(again.propose(torch.zeros(64, 2)), expected)
    assert int(again.episodes) == 120 and int(again.fits) == 2


@pytest.mark.parametrize("kwargs, message", [
    ({"fit_every": 0}, "fit_every must be >= 1"), ({"max_components": 1}, "max_components must be >= 2"),
    ({"uniform_prob": 1.5}, r"uniform_prob must be in \[0, 1\]"),
])
def test_alp_gmm_refuses_bad_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ALPGMMGoalProposer([0.0, 0.0], [1.0, 1.0], **kwargs)


def test_alp_is_the_absolute_return_change_at_the_nearest_earlier_goal():
    teacher = ALPGMMGoalProposer([0.0, 0.0], [10.0, 10.0], fit_every=1000)
    goals = torch.tensor([[1.0, 1.0], [9.0, 9.0], [5.0, 5.0], [2.0, 2.0], [8.0, 8.0], [5.0, 6.0], [1.2, 1.0], [8.5, 9.0]])
    returns = torch.tensor([-10.0, -40.0, -20.0, -30.0, -30.0, -30.0, -50.0, -5.0])
    teacher.update(feedback(goals, returns))
    alps = teacher.alps[: len(goals)]
    assert alps[:6].tolist() == [0.0] * 6  # no ALP before 6 episodes
    assert alps[6].item() == pytest.approx(40.0)  # nearest (1, 1): |-50 - -10|
    assert alps[7].item() == pytest.approx(35.0)  # nearest (9, 9): |-5 - -40|, a drop counts as much as a rise


def test_alp_is_measured_at_the_nearest_earlier_goal_in_goal_space_not_in_the_unit_box():
    """In a 10 x 100 box, (5, 0) is nearer (0, 0) (5 away) than (5, 20) (20 away), though
    (5, 20) is nearer in the box scaled to [0, 1]^2."""
    teacher = ALPGMMGoalProposer([0.0, 0.0], [10.0, 100.0], fit_every=1000)
    goals = torch.tensor([[0.0, 0.0], [5.0, 20.0], [10.0, 100.0], [10.0, 90.0], [0.0, 100.0], [0.0, 90.0], [5.0, 0.0]])
    teacher.update(feedback(goals, torch.tensor([-10.0, -40.0, -1.0, -1.0, -1.0, -1.0, -50.0])))
    assert teacher.alps[6].item() == pytest.approx(40.0)  # |-50 - -10|, not |-50 - -40|


def test_alp_gmm_without_any_progress_samples_every_component_alike():
    """All ALPs 0 at a fit (every episode failed alike): goals come from the mixture, each component
    alike, as the reference's proportional choice does, so they stay where goals were tried."""
    torch.manual_seed(0)
    teacher = ALPGMMGoalProposer([0.0, 0.0], [10.0, 10.0], fit_every=100, uniform_prob=0.2)
    teacher.update(feedback(2.0 * torch.rand(100, 2), torch.full((100,), -50.0)))
    assert int(teacher.fits) == 1 and float(teacher.alps[:100].abs().sum()) == 0.0
    weights = teacher.weights[teacher.weights > 0]
    torch.testing.assert_close(weights, torch.full_like(weights, 1.0 / len(weights)))
    share = (teacher.propose(torch.zeros(4000, 2)) <= 2.5).all(-1).float().mean()
    assert share > 0.75  # 0.8 from the mixture (near [0, 2]^2), 0.2 uniform (1/16 of them inside)


@pytest.mark.parametrize("script", ["train_dicurl", "train_fetch"])
def test_alp_gmm_trains_in_both_recipes(tiny_config, script):
    """method=alp_gmm: every finished episode reaches the teacher, whose fit follows."""
    from torchrl_dicurl.trainers import build_run

    run = build_run(tiny_config("method=alp_gmm", "total_steps=300", script=script))
    assert isinstance(run.proposer, ALPGMMGoalProposer)
    run.proposer.fit_every = 3  # the tiny maze run finishes 3 episodes
    run.trainer.train()
    assert int(run.proposer.episodes) >= 2 and int(run.proposer.fits) >= 1
    goals = run.proposer.propose(torch.zeros(100, run.proposer.goal_dim))
    assert ((goals >= run.proposer.goal_low) & (goals <= run.proposer.goal_high)).all()


# ---------------------------------------------------------------------------- ACL
def drive_acl(teacher: ACLGoalProposer, episodes: int, learning_arm: int | None) -> None:
    """Episodes on the teacher's arms: the learning arm's return jumps between -50 and 0
    (progress), every other arm's stays at -50."""
    for i in range(episodes):
        goal, arm = teacher.propose_with_ids(torch.zeros(1, 2))
        ret = torch.tensor([-50.0 * (i % 2) if int(arm) == learning_arm else -50.0])
        teacher.update(feedback(goal, ret, arm))


def test_acl_weights_move_to_the_arm_with_progress():
    torch.manual_seed(0)
    teacher = ACLGoalProposer([0.0, 0.0], [10.0, 10.0], bins=4)
    drive_acl(teacher, 600, learning_arm=5)
    p = teacher.arm_probabilities()
    assert int(p.argmax()) == 5 and float(p[5]) > 0.5  # uniform: 1/16
    goals, arms = teacher.propose_with_ids(torch.zeros(1000, 2))
    low, high = teacher.centres[5] - teacher.half_cell, teacher.centres[5] + teacher.half_cell
    assert ((goals >= low) & (goals <= high)).all(-1).float().mean() > 0.5


def test_acl_without_progress_stays_uniform():
    torch.manual_seed(0)
    teacher = ACLGoalProposer([0.0, 0.0], [10.0, 10.0], bins=4)
    drive_acl(teacher, 600, learning_arm=None)
    torch.testing.assert_close(teacher.arm_probabilities(), torch.full((16,), 1 / 16))


def test_acl_goals_lie_in_their_arms_cell_and_pinned_dimensions_stay_pinned():
    torch.manual_seed(0)
    teacher = ACLGoalProposer([0.0, 0.0, 0.4], [10.0, 5.0, 0.4], bins=5)
    assert teacher.n_arms == 25  # z has zero width: one cell
    goals, arms = teacher.propose_with_ids(torch.zeros(500, 3))
    centres = teacher.centres[arms]
    assert ((goals - centres).abs() <= teacher.half_cell + 1e-6).all()
    assert (goals[:, 2] == 0.4).all()


def test_acl_progress_is_scaled_by_the_running_range():
    teacher = ACLGoalProposer([0.0, 0.0], [1.0, 1.0], bins=2)
    assert teacher._progress(0, -10.0) == 0.0  # first visit: no progress, range still empty
    assert teacher._progress(0, -30.0) == 1.0  # 20, the largest yet: the top of [-1, 1]
    assert teacher._progress(0, -25.0) == pytest.approx(2 * 5 / 20 - 1)  # 5 in the range [0, 20]


def test_acl_state_dict_round_trip():
    torch.manual_seed(0)
    teacher = ACLGoalProposer([0.0, 0.0], [10.0, 10.0], bins=4)
    drive_acl(teacher, 100, learning_arm=3)
    again = ACLGoalProposer([0.0, 0.0], [10.0, 10.0], bins=4)
    again.load_state_dict(teacher.state_dict())
    torch.testing.assert_close(again.arm_probabilities(), teacher.arm_probabilities())
    assert int(again.updates) == 100 and bool(again.visited.any())


def test_acl_trains_in_the_maze_recipe(tiny_config):
    from torchrl_dicurl.trainers import build_run

    run = build_run(tiny_config("method=acl", "total_steps=300"))
    assert isinstance(run.proposer, ACLGoalProposer) and run.proposer.n_arms == 400
    run.trainer.train()
    assert int(run.proposer.updates) >= 2  # each finished episode reached Exp3.S with its arm


# ---------------------------------------------------------------------------- CURROT
class TargetContext:
    """What a CURROT refresh reads: desired goals around (8, 8)."""

    def desired_goals(self, n: int) -> torch.Tensor:
        return torch.tensor([8.0, 8.0]) + 0.5 * torch.randn(n, 2)


def start_particles(n: int = 100) -> torch.Tensor:
    return torch.rand(n, 2) * 4 - 2  # the start cell [-2, 2]^2


def drive_currot(teacher: CURROTGoalProposer, solvable, refreshes: int, episodes: int = 50) -> None:
    """``episodes`` episodes on the teacher's goals (success where ``solvable``), then a refresh."""
    for _ in range(refreshes):
        goals = teacher.propose(torch.zeros(episodes, 2))
        fb = feedback(goals, torch.zeros(episodes))
        fb.success = solvable(goals)
        teacher.update(fb)
        teacher.refresh(TargetContext())


def everywhere(goals: torch.Tensor) -> torch.Tensor:
    return torch.ones(len(goals), dtype=torch.bool)


def near_start(goals: torch.Tensor) -> torch.Tensor:
    return goals.norm(dim=-1) < 3.0


def test_currot_particles_reach_the_target_when_every_goal_succeeds():
    torch.manual_seed(0)
    teacher = CURROTGoalProposer([-2.0, -2.0], [10.0, 10.0], start_particles(), ball_samples=50)
    drive_currot(teacher, everywhere, 12)
    assert bool(teacher.delta_reached)
    assert (teacher.particles.mean(0) - 8.0).abs().max() < 0.5
    assert teacher.particles.std(0).min() > 0.2  # spread like the target (std 0.5), not collapsed


def test_currot_particles_stop_where_performance_stops():
    """Success only within 3 of the start: the particles advance to that edge, not past it."""
    torch.manual_seed(0)
    teacher = CURROTGoalProposer([-2.0, -2.0], [10.0, 10.0], start_particles(), ball_samples=50)
    start_distance = (teacher.particles - 8.0).norm(dim=-1).mean()
    drive_currot(teacher, near_start, 12)
    assert (teacher.particles - 8.0).norm(dim=-1).mean() < start_distance - 1.0  # they moved toward (8, 8)
    assert teacher.particles.norm(dim=-1).max() < 3.3  # ... only as far as success holds
    assert near_start(teacher.propose(torch.zeros(500, 2))).float().mean() > 0.8


def test_currot_success_buffer_waits_for_delta_then_keeps_successes():
    teacher = CURROTGoalProposer([-2.0, -2.0], [10.0, 10.0], start_particles(10), delta=0.8)
    goals = torch.arange(8.0)[:, None].repeat(1, 2)
    teacher._update_success_buffer(goals, torch.tensor([1.0, 0, 0, 0, 0, 0, 1, 0]), goals)
    assert int(teacher.success_size) == 8 and not bool(teacher.delta_reached)  # median 0: not reached
    assert teacher.success_perf[:2].tolist() == [1.0, 1.0]  # kept best first
    teacher._update_success_buffer(goals[:4], torch.tensor([1.0, 1, 1, 0]), goals)
    # new episodes at or above the median (0) go in; 5 of the 10 kept are successes: median 0.5
    assert int(teacher.success_size) == 10 and not bool(teacher.delta_reached)
    teacher._update_success_buffer(goals[:4], torch.tensor([1.0, 1, 1, 1]), goals)
    assert bool(teacher.delta_reached)  # 9 of 10 successes
    teacher._update_success_buffer(goals[:3], torch.tensor([0.0, 1.0, 0.0]), goals)
    assert int(teacher.failure_count) == 2  # failures after delta go to the ring
    assert teacher.success_perf[: int(teacher.success_size)].min() == 1.0  # the success replaced the last failure


def test_currot_success_buffer_median_of_an_even_count_is_the_middle_twos_mean():
    """A buffer of one success and one failure has median 0.5, so a new failure stays out."""
    teacher = CURROTGoalProposer([-2.0, -2.0], [10.0, 10.0], start_particles(10), delta=0.8)
    goals = torch.arange(2.0)[:, None].repeat(1, 2)
    teacher._update_success_buffer(goals, torch.tensor([1.0, 0.0]), goals)
    teacher._update_success_buffer(goals, torch.tensor([0.0, 1.0]), goals)
    assert int(teacher.success_size) == 3 and teacher.success_perf[:3].tolist() == [1.0, 1.0, 0.0]


def test_currot_state_dict_round_trip_keeps_pending_episodes():
    torch.manual_seed(0)
    teacher = CURROTGoalProposer([-2.0, -2.0], [10.0, 10.0], start_particles(), ball_samples=20)
    drive_currot(teacher, near_start, 2)
    teacher.update(feedback(torch.zeros(5, 2), torch.zeros(5)))
    again = CURROTGoalProposer([-2.0, -2.0], [10.0, 10.0], start_particles(), ball_samples=20)
    again.load_state_dict(teacher.state_dict())
    torch.testing.assert_close(again.particles, teacher.particles)
    assert int(again.updates) == 2 and again.ready(None) and len(again._pending[0][0]) == 5
    torch.manual_seed(1)
    teacher.refresh(TargetContext())
    torch.manual_seed(1)
    again.refresh(TargetContext())
    torch.testing.assert_close(again.particles, teacher.particles)


@pytest.mark.parametrize("kwargs, message", [
    ({"delta": 0.0}, r"delta is a success rate bound in \(0, 1\]"), ({"eps": -1.0}, "eps must be positive"),
    ({"initial_particles": torch.zeros(5, 3)}, r"initial_particles must be \(n >= 2, 2\)"),
])
def test_currot_refuses_bad_settings(kwargs, message):
    kwargs = {"initial_particles": torch.zeros(5, 2), **kwargs}
    with pytest.raises(ValueError, match=message):
        CURROTGoalProposer([0.0, 0.0], [1.0, 1.0], **kwargs)


def test_nadaraya_watson_falls_back_to_the_nearest_points_far_from_data():
    points, values = torch.tensor([[0.0, 0.0], [0.1, 0.0], [5.0, 5.0]]), torch.tensor([1.0, 1.0, 0.0])
    predicted = nadaraya_watson(torch.tensor([[0.05, 0.0], [5.0, 5.1], [50.0, 50.0]]), points, values, 0.3)
    assert predicted[:2].tolist() == [1.0, 0.0]
    assert float(predicted[2]) == pytest.approx(2 / 3)  # the kernel vanishes: the plain mean of the nearest


@pytest.mark.parametrize("script", ["train_dicurl", "train_fetch"])
def test_currot_trains_in_both_recipes(tiny_config, script):
    """method=currot: the particles start where the task is easy and are refreshed from feedback."""
    from torchrl_dicurl.trainers import build_run

    run = build_run(tiny_config("method=currot", "total_steps=300", script=script))
    teacher = run.proposer
    assert isinstance(teacher, CURROTGoalProposer) and teacher.n_particles == 500
    if script == "train_dicurl":
        assert (teacher.particles.abs() <= 2.0).all()  # the start cell
    teacher.refresh_every = 1
    run.trainer.train()
    assert int(teacher.updates) >= 1 and int(teacher.success_size) >= 1


# ---------------------------------------------------------------------------- PLR
def plr_feedback(goals: torch.Tensor, ids: torch.Tensor, before_success: torch.Tensor, length: int = 10,
                 gamma: float = 0.99) -> EpisodeFeedback:
    """Episodes of ``length`` steps whose observation is the step index (2-D), with ``-before_success``
    as the sparse return."""
    n = len(goals)
    fb = feedback(goals, -(1 - gamma ** before_success) / (1 - gamma), ids)
    fb.returns, fb.lengths = -before_success.float(), torch.full((n,), length)
    fb.observations = torch.arange(float(length))[None, :, None].expand(n, length, 2).clone()
    return fb


def constant_value(teacher: PLRGoalProposer, value: float) -> None:
    """Makes the teacher's V equal ``value`` everywhere."""
    with torch.no_grad():
        teacher.value[-1].weight.zero_()
        teacher.value[-1].bias.fill_(value)


def test_plr_replay_distribution_follows_scores_and_staleness():
    scores, staleness = torch.tensor([0.3, 0.9, 0.1, 0.5]), torch.tensor([0.0, 1.0, 9.0, 0.0])
    by_score = replay_distribution(scores, staleness, beta=0.15, rho=0.0)
    assert by_score.argsort(descending=True).tolist() == [1, 3, 0, 2]
    assert float(by_score[1] + by_score[3]) > 0.98  # beta 0.15: the top two ranks, without overflow
    torch.testing.assert_close(replay_distribution(scores, staleness, beta=0.15, rho=1.0), staleness / 10)
    torch.testing.assert_close(replay_distribution(scores, torch.zeros(4), 0.15, 1.0), torch.full((4,), 0.25))


def test_plr_scores_new_goals_and_keeps_the_highest():
    teacher = PLRGoalProposer([0.0, 0.0], [10.0, 10.0], obs_dim=2, buffer_size=2)
    teacher.update(plr_feedback(torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]), torch.full((3,), -1),
                                torch.tensor([10, 0, 5])))
    assert int(teacher.size) == 2
    constant_value(teacher, -100.0)  # the score is R + 100
    teacher.scores.copy_(torch.tensor([1.0, 2.0]))
    teacher.update(plr_feedback(torch.tensor([[4.0, 4.0], [5.0, 5.0]]), torch.full((2,), -1), torch.tensor([100, 3])))
    # [4, 4]: R ~ -63.4, score ~ 36.6 replaces the lowest (1.0); [5, 5]: R ~ -2.97, score ~ 97 replaces 2.0
    assert sorted(teacher.goals[:2, 0].tolist()) == [4.0, 5.0]
    assert float(teacher.scores.max()) == pytest.approx(100 - (1 - 0.99**3) / 0.01, abs=1e-3)


def test_plr_replayed_goal_scores_against_its_best_return_and_resets_its_staleness():
    teacher = PLRGoalProposer([0.0, 0.0], [10.0, 10.0], obs_dim=2)
    goals = torch.tensor([[1.0, 1.0], [2.0, 2.0]])
    teacher.update(plr_feedback(goals, torch.full((2,), -1), torch.tensor([2, 20])))
    constant_value(teacher, -50.0)
    teacher.update(plr_feedback(goals[1:], torch.tensor([1]), torch.tensor([30])))  # worse than its first visit
    best = -(1 - 0.99**20) / 0.01
    assert float(teacher.max_returns[1]) == pytest.approx(best)
    assert float(teacher.scores[1]) == pytest.approx(best + 50, abs=1e-4)  # R_max - V, not this episode's R
    assert teacher.staleness.tolist()[:2] == [2.0, 0.0]


def test_plr_a_reused_slot_counts_as_a_new_goal():
    teacher = PLRGoalProposer([0.0, 0.0], [10.0, 10.0], obs_dim=2)
    teacher.update(plr_feedback(torch.tensor([[1.0, 1.0]]), torch.tensor([-1]), torch.tensor([5])))
    teacher.update(plr_feedback(torch.tensor([[7.0, 7.0]]), torch.tensor([0]), torch.tensor([5])))  # slot 0 is (1, 1)
    assert int(teacher.size) == 2 and teacher.goals[1].tolist() == [7.0, 7.0]


def test_plr_scores_and_trains_on_the_steps_up_to_the_first_success_only():
    """With residual goals an episode goes on past its goal; PLR reads it as the reference's
    episode that ends there: with V(s_t) = -t, a new goal reached at step 2 of 10 scores
    mean_t max(R + t, 0) over t = 0..2, and only those 3 steps wait for V's training."""

    class MinusStep(torch.nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return -x[..., :1]  # the observation is the step index

    teacher = PLRGoalProposer([0.0, 0.0], [10.0, 10.0], obs_dim=2)
    teacher.value = MinusStep()
    teacher.update(plr_feedback(torch.tensor([[1.0, 1.0], [2.0, 2.0]]), torch.full((2,), -1), torch.tensor([2, 10])))
    reached = -(1 - 0.99**2) / 0.01
    failed = -(1 - 0.99**10) / 0.01
    assert float(teacher.scores[0]) == pytest.approx(sum(max(reached + t, 0) for t in range(3)) / 3, abs=1e-4)
    assert float(teacher.scores[1]) == pytest.approx(sum(max(failed + t, 0) for t in range(10)) / 10, abs=1e-4)
    inputs, targets = teacher._waiting[0]
    assert len(inputs) == 3 + 10 and targets[:3].tolist() == pytest.approx([reached, -1.0, 0.0], abs=1e-4)


def test_plr_replays_buffer_goals_at_the_replay_rate():
    torch.manual_seed(0)
    teacher = PLRGoalProposer([0.0, 0.0], [10.0, 10.0], obs_dim=2)
    goals, ids = teacher.propose_with_ids(torch.zeros(100, 2))
    assert (ids == -1).all()  # an empty buffer: every goal is new
    teacher.update(plr_feedback(goals[:5], ids[:5], torch.tensor([1, 2, 3, 4, 5])))
    goals, ids = teacher.propose_with_ids(torch.zeros(4000, 2))
    assert (ids >= 0).float().mean() == pytest.approx(0.55, abs=0.03)
    torch.testing.assert_close(goals[ids >= 0], teacher.goals[ids[ids >= 0]])  # replayed without noise


def test_plr_value_network_learns_the_sparse_returns_to_go():
    """Every episode fails after 20 steps: V(s_t) should become -(1 - 0.99^(20 - t)) / 0.01."""
    torch.manual_seed(0)
    teacher = PLRGoalProposer([0.0, 0.0], [10.0, 10.0], obs_dim=2, value_every=200)
    episodes = plr_feedback(torch.full((10, 2), 5.0), torch.full((10,), -1), torch.full((10,), 20), length=20)
    inputs = torch.cat([episodes.observations[0], torch.full((20, 2), 5.0)], dim=-1)
    expected = -(1 - 0.99 ** (20 - torch.arange(20.0))) / 0.01

    def error() -> float:
        with torch.no_grad():
            return float((teacher.value(inputs).squeeze(-1) - expected).abs().mean())

    before = error()
    trainings = sum("curriculum/plr_value_loss" in teacher.update(episodes) for _ in range(3))
    assert trainings == 3  # 200 fed-back steps each time
    assert error() < 0.05 * before


def test_plr_state_dict_round_trip():
    torch.manual_seed(0)
    teacher = PLRGoalProposer([0.0, 0.0], [10.0, 10.0], obs_dim=2, value_every=30)
    for i in range(3):  # two failed episodes, 20 steps each: a training at the second, the third's waiting
        teacher.update(plr_feedback(torch.rand(2, 2) * 10, torch.full((2,), -1), torch.tensor([10 + i, 10])))
    again = PLRGoalProposer([0.0, 0.0], [10.0, 10.0], obs_dim=2, value_every=30)
    again.load_state_dict(teacher.state_dict())
    torch.testing.assert_close(again.replay_probabilities(), teacher.replay_probabilities())
    assert len(again._waiting) == len(teacher._waiting) == 1 and again.value_optimizer.state_dict()["state"]
    torch.manual_seed(1)
    expected = teacher.propose_with_ids(torch.zeros(50, 2))
    torch.manual_seed(1)
    torch.testing.assert_close(again.propose_with_ids(torch.zeros(50, 2)), expected)


def test_plr_refuses_feedback_without_observations():
    teacher = PLRGoalProposer([0.0, 0.0], [1.0, 1.0], obs_dim=2)
    with pytest.raises(ValueError, match="keep_observations=True"):
        teacher.update(feedback(torch.zeros(1, 2), torch.zeros(1)))


@pytest.mark.parametrize("script", ["train_dicurl", "train_fetch"])
def test_plr_trains_in_both_recipes(tiny_config, script):
    """method=plr: the hook asks for every step's observation; finished episodes fill the buffer."""
    from torchrl_dicurl.trainers import build_run

    run = build_run(tiny_config("method=plr", "total_steps=300", script=script))
    assert isinstance(run.proposer, PLRGoalProposer)
    run.proposer.value_every = 50
    run.trainer.train()
    assert int(run.proposer.size) >= 2
    assert (run.proposer.scores[: int(run.proposer.size)] >= 0).all()


# ---------------------------------------------------------------------------- GoalGAN
def small_goal_gan(**kwargs) -> GoalGANGoalProposer:
    return GoalGANGoalProposer([0.0, 0.0], [10.0, 10.0], **{"pool_size": 60, "update_size": 50,
                                                           "pretrain_iterations": 50, **kwargs})


def result(teacher: GoalGANGoalProposer, slot: int, success: bool, goal: torch.Tensor | None = None) -> EpisodeFeedback:
    goal = teacher.pool[slot : slot + 1].clone() if goal is None else goal
    fb = feedback(goal, torch.zeros(1), torch.tensor([slot]))
    fb.success = torch.tensor([success])
    return fb


def test_goal_gan_labels_a_goal_after_its_rollouts_and_keeps_its_successes():
    torch.manual_seed(0)
    teacher = small_goal_gan()
    for success in (True, False, True):
        teacher.update(result(teacher, 0, success))
    assert int(teacher.label_count) == 0  # 3 of 4 rollouts
    teacher.update(result(teacher, 0, False))
    teacher.update(result(teacher, 0, True))  # a fifth result of a labelled goal is ignored
    assert int(teacher.label_count) == 1 and teacher.labels[0] == 1.0  # 2 of 4: GOID
    teacher.update(result(teacher, 1, True, goal=teacher.pool[2:3].clone()))  # not slot 1's goal: ignored
    assert int(teacher.tries[1]) == 0
    for _ in range(4):
        teacher.update(result(teacher, 1, True))
    assert teacher.labels[1] == 0.0 and int(teacher.success_size) == 1  # too easy: the success buffer
    torch.testing.assert_close(teacher.success_goals[0], teacher.pool[1])
    teacher._pool[3] = teacher.pool[1] + 0.05  # within 0.01 of the box diagonal (0.14)
    for _ in range(4):
        teacher.update(result(teacher, 3, True))
    assert int(teacher.success_size) == 1  # a near duplicate is not stored


def test_goal_gan_is_not_trained_without_a_goid_label():
    torch.manual_seed(0)
    teacher = small_goal_gan(update_size=2)
    before = [p.clone() for p in teacher.generator.parameters()]
    old_pool = teacher.pool.clone()
    for slot in (0, 1):
        for _ in range(4):
            teacher.update(result(teacher, slot, False))
    assert int(teacher.trainings) == 0 and int(teacher.label_count) == 0
    assert all(torch.equal(a, b) for a, b in zip(before, teacher.generator.parameters()))
    assert not torch.equal(old_pool, teacher.pool) and int(teacher.tries.sum()) == 0  # a new pool, fresh counts


def test_goal_gan_learns_to_generate_goals_of_intermediate_difficulty():
    """Success 0.5 in the square [0, 2.5]^2, never elsewhere: the pool moves into the square."""
    torch.manual_seed(0)
    teacher = small_goal_gan(pretrain_iterations=200)
    before = in_progress_square(teacher.pool).float().mean()
    for _ in range(3000):  # about 4 x 50 results per training (some go to the success buffer)
        if int(teacher.trainings) == 3:
            break
        goal, slot = teacher.propose_with_ids(torch.zeros(1, 2))
        fb = feedback(goal, torch.zeros(1), slot)
        fb.success = in_progress_square(goal) & (torch.rand(1) < 0.5)
        teacher.update(fb)
    assert before < 0.1 and in_progress_square(teacher.pool).float().mean() > 0.6


def test_goal_gan_replays_success_buffer_goals_at_p_old():
    torch.manual_seed(0)
    teacher = small_goal_gan()
    goals, ids = teacher.propose_with_ids(torch.zeros(500, 2))
    assert (ids >= 0).all()  # an empty success buffer
    teacher.success_goals[0] = torch.tensor([5.0, 5.0])
    teacher.success_size.fill_(1)
    goals, ids = teacher.propose_with_ids(torch.zeros(4000, 2))
    assert (ids == -1).float().mean() == pytest.approx(0.2, abs=0.03)
    assert (goals[ids == -1] - 5.0).std() == pytest.approx(1.0, abs=0.1)  # noise 0.1 of the width 10


def test_goal_gan_state_dict_round_trip():
    torch.manual_seed(0)
    teacher = small_goal_gan(update_size=2)
    for slot in (0, 1):
        for success in (True, False, True, False):
            teacher.update(result(teacher, slot, success))
    assert int(teacher.trainings) == 1
    again = small_goal_gan(update_size=2)
    again.load_state_dict(teacher.state_dict())
    torch.testing.assert_close(again.pool, teacher.pool)
    assert again.generator_optimizer.state_dict()["state"]
    torch.manual_seed(1)
    expected = teacher._generate(5)
    torch.manual_seed(1)
    torch.testing.assert_close(again._generate(5), expected)


@pytest.mark.parametrize("script", ["train_dicurl", "train_fetch"])
def test_goal_gan_trains_in_both_recipes(tiny_config, script):
    from torchrl_dicurl.trainers import build_run

    run = build_run(tiny_config("method=goal_gan", "total_steps=300", script=script))
    teacher = run.proposer
    assert isinstance(teacher, GoalGANGoalProposer) and len(teacher.pool) == 250
    teacher.n_rollouts = 1
    run.trainer.train()
    assert int(teacher.label_count) >= 2  # every finished episode's pool goal was labelled by its id
    assert ((teacher.pool >= teacher.goal_low) & (teacher.pool <= teacher.goal_high)).all()


@pytest.mark.parametrize("build", [
    lambda: ALPGMMGoalProposer(None, None), lambda: ACLGoalProposer(None, None),
    lambda: CURROTGoalProposer(None, None, torch.zeros(5, 2)), lambda: PLRGoalProposer(None, None, obs_dim=2),
    lambda: GoalGANGoalProposer(None, None), lambda: VDSGoalProposer(None, None, obs_dim=2, action_dim=2),
    lambda: GRADIENTGoalProposer(None, None, torch.zeros(5, 2), torch.ones(5, 2)),
], ids=["alp_gmm", "acl", "currot", "plr", "goal_gan", "vds", "gradient"])
def test_box_teachers_refuse_to_be_built_without_a_goal_box(build):
    with pytest.raises(ValueError, match="needs a goal box: give goal_low and goal_high"):
        build()


# ---------------------------------------------------------------------------- VDS
def test_vds_draws_candidates_in_proportion_to_their_disagreement():
    torch.manual_seed(0)
    teacher = VDSGoalProposer([0.0, 0.0], [10.0, 10.0], obs_dim=6, action_dim=2, candidates=4)
    goals = teacher.propose(torch.zeros(2000, 2))
    assert goals.min() >= 0 and goals.max() <= 10 and goals.std(0).min() > 2.5  # uniform before a refresh
    teacher.candidates.copy_(torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0]]))
    teacher.weights.copy_(torch.tensor([0.0, 3.0, 1.0, 0.0]))
    teacher.refreshes.fill_(1)
    picked = teacher.propose(torch.zeros(4000, 2))[:, 0]
    assert set(picked.tolist()) == {2.0, 3.0} and (picked == 2.0).float().mean() == pytest.approx(0.75, abs=0.03)
    teacher.weights.zero_()  # no disagreement anywhere: uniform over the candidates
    assert len(set(teacher.propose(torch.zeros(500, 2))[:, 0].tolist())) == 4


def test_vds_ensemble_members_are_independent_networks():
    ensemble = EnsembleQ(3, 4)
    x = torch.randn(3, 10, 4)
    out = ensemble(x)
    with torch.no_grad():
        ensemble.weights[0][1].zero_()  # change member 1 only
    again = ensemble(x)
    torch.testing.assert_close(again[[0, 2]], out[[0, 2]])
    assert not torch.allclose(again[1], out[1])


def test_vds_learns_td_values_and_scores_candidates_in_the_maze_recipe(tiny_config):
    """method=vds: refreshes train the ensemble on the stored transitions (its TD loss falls),
    then score the candidates by disagreement at pooled start states."""
    from torchrl_dicurl.trainers import build_run

    torch.manual_seed(0)
    run = build_run(tiny_config("method=vds", "total_steps=300"))
    teacher = run.proposer
    assert isinstance(teacher, VDSGoalProposer) and teacher.refresh_every == 100
    run.trainer.train()
    teacher.epochs, teacher.batches, teacher.batch_size = 1, 25, 64
    teacher.gamma = 0.0  # the TD target is then the stored reward itself: a regression that must fit
    ctx = run.trainer._modules["curriculum"].context()
    assert teacher.ready(ctx)
    losses = [teacher.refresh(ctx)["curriculum/vds_ensemble_loss"] for _ in range(4)]
    assert losses[-1] < 0.2 * losses[0]
    assert int(teacher.refreshes) == 4 and (teacher.weights >= 0).all() and float(teacher.weights.sum()) > 0
    again = VDSGoalProposer(teacher.goal_low, teacher.goal_high, obs_dim=6, action_dim=2, candidates=len(teacher.candidates))
    again.load_state_dict(teacher.state_dict())
    obs, goal, action = torch.zeros(3, 6), torch.ones(3, 2), torch.zeros(3, 2)
    torch.testing.assert_close(again.q_values(obs, goal, action), teacher.q_values(obs, goal, action))
    assert again.optimizer.state_dict()["state"]


def test_vds_td_targets_stop_where_a_stored_transition_reaches_its_goal(monkeypatch):
    """Residual goals store no termination; VDS's ensemble must still stop bootstrapping where
    the goal is reached (the maze's rule): on transitions that all reach their goal with reward
    -1, every member's Q goes to -1, not to the bootstrapped -1 / (1 - gamma) = -10."""
    from tensordict import TensorDict

    from torchrl_dicurl.curriculum.contract import RefreshContext
    from torchrl_dicurl.curriculum.teachers import vds
    from torchrl_dicurl.data import make_her_replay_buffer

    torch.manual_seed(0)
    n = 256
    never = torch.zeros(n, 1, dtype=torch.bool)
    data = TensorDict({
        "observation": torch.randn(n, 2), "desired_goal": torch.zeros(n, 2), "action": torch.zeros(n, 2),
        "next": {"observation": torch.randn(n, 2), "achieved_goal": 0.1 * torch.rand(n, 2),
                 "reward": -torch.ones(n, 1), "done": never, "terminated": never, "truncated": never},
    }, [n])
    rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=n, success_distance=0.5)
    rb.extend(data)
    monkeypatch.setattr(vds, "agent_action", lambda loss, obs, goal, random_action: torch.zeros(len(obs), 2))
    ctx = RefreshContext(rb, pool=None, desired_goal_sampler=lambda k: torch.zeros(k, 2))
    teacher = VDSGoalProposer([-1.0, -1.0], [1.0, 1.0], obs_dim=2, action_dim=2, gamma=0.9, lr=3e-3,
                              epochs=15, batches=20)  # 13 transitions a member: 256 / 20 + 1
    teacher._train(ctx)
    q = teacher.q_values(data["observation"], data["desired_goal"], data["action"])
    assert q.mean().item() == pytest.approx(-1.0, abs=0.3), q.mean()


def test_vds_mini_batch_grows_with_the_buffer_and_refreshes_every_10000_steps(tiny_config):
    """The reference's per-member batch is its buffer's size / 80 + 1 (626 when its 50,000 are
    full); its refresh comes every 10,000 env steps, 100 episodes of U's 100 steps, 50 of Spiral's 200."""
    from torchrl_dicurl.trainers import build_run

    teacher = VDSGoalProposer([0.0, 0.0], [1.0, 1.0], obs_dim=2, action_dim=2)
    assert [teacher.member_batch(n) for n in (10, 8_000, 50_000, 1_000_000)] == [1, 101, 626, 626]
    spiral = build_run(tiny_config("method=vds", "env=PointSpiralMaze")).proposer
    assert spiral.refresh_every == 50


def test_vds_refuses_an_ensemble_of_one():
    with pytest.raises(ValueError, match="members must be >= 2"):
        VDSGoalProposer([0.0, 0.0], [1.0, 1.0], obs_dim=2, action_dim=2, members=1)


def test_vds_refreshes_in_the_fetch_recipe_with_ddpgs_actor(tiny_config):
    from torchrl_dicurl.trainers import build_run

    run = build_run(tiny_config("method=vds", "total_steps=300", script="train_fetch"))
    teacher = run.proposer
    run.trainer.train()
    teacher.epochs, teacher.batches, teacher.batch_size = 1, 2, 32
    teacher.refresh(run.trainer._modules["curriculum"].context())
    goals = teacher.propose(torch.zeros(50, 3))
    assert int(teacher.refreshes) == 1 and ((goals >= teacher.goal_low) & (goals <= teacher.goal_high)).all()
    assert (goals[:, 2] == teacher.goal_low[2]).all()  # FetchPush: z pinned to the table


# ---------------------------------------------------------------------------- GRADIENT
def gradient_teacher(**kwargs) -> GRADIENTGoalProposer:
    """Source N(0, I), target N((8, 8), I) (100 points each, as the repository's U maze)."""
    torch.manual_seed(0)
    source, target = torch.randn(100, 2), torch.randn(100, 2) + 8.0
    return GRADIENTGoalProposer([-4.0, -4.0], [12.0, 12.0], source, target, **kwargs)


def w2(x: torch.Tensor, y: torch.Tensor) -> float:
    import ot

    return float(ot.emd2([], [], ot.dist(x.double().numpy(), y.double().numpy()))) ** 0.5


def gradient_episodes(teacher: GRADIENTGoalProposer, n: int, success: bool, length: int = 20) -> EpisodeFeedback:
    """``n`` episodes of ``length`` steps, successful at their last step or never (residual goals
    would make them 100 steps long: the stage test must not read the length)."""
    fb = feedback(teacher.propose(torch.zeros(n, 2)), torch.zeros(n))
    fb.success, fb.lengths = torch.full((n,), success), torch.full((n,), 100)
    fb.returns = torch.full((n,), -float(length - 1 if success else length))
    return fb


def test_gradient_stages_lie_on_the_wasserstein_geodesic():
    """Stage k is at t = k / K: W2(mu_0, mu_t) = t W2(mu_0, nu) and W2(mu_t, nu) = (1 - t) W2(mu_0, nu)."""
    teacher = gradient_teacher(stages=4)
    source, target = teacher.stage_goals().clone(), (teacher.pair_ends).clone()
    total = w2(source, target)
    for k in range(1, 5):
        teacher.advance()
        stage = teacher.stage_goals()
        assert w2(source, stage) == pytest.approx(k / 4 * total, rel=1e-3)
        assert w2(stage, target) == pytest.approx((1 - k / 4) * total, rel=1e-3, abs=1e-3)
    torch.testing.assert_close(teacher.stage_goals().mean(0), target.mean(0))


def test_gradient_goals_are_noisy_stage_points():
    teacher = gradient_teacher(noise_std=0.1)
    teacher.advance()
    goals = teacher.propose(torch.zeros(4000, 2))
    nearest = torch.cdist(goals, teacher.stage_goals()).min(-1).values
    assert nearest.max() < 0.6 and nearest.mean() > 0.03  # N(0, 0.1^2) around the support
    torch.testing.assert_close(goals.mean(0), teacher.stage_goals().mean(0), atol=0.1, rtol=0)


def test_gradient_advances_while_returns_hold_and_stops_when_they_drop():
    teacher = gradient_teacher(stages=10, test_every=50)
    for _ in range(3):  # 150 successful 20-step episodes: return 0.81, three tests passed
        stats = teacher.update(gradient_episodes(teacher, 50, success=True))
    assert int(teacher.stage) == 3 and stats["curriculum/gradient_test_return"] == pytest.approx(0.81)
    teacher.update(gradient_episodes(teacher, 49, success=False))
    teacher.update(gradient_episodes(teacher, 1, success=True))
    assert int(teacher.stage) == 3  # the test failed: the goals stay on the stage
    teacher.update(gradient_episodes(teacher, 10, success=True))
    assert int(teacher.stage) == 3 and int(teacher._test_count) == 10  # a test needs 50 episodes


def test_gradient_stage_test_is_the_return_threshold_on_the_gradient_maze_reward():
    assert gradient_maze_return(torch.tensor([True, True, False]), torch.tensor([0.0, -50.0, -100.0])).tolist() == \
        pytest.approx([1.0, 0.5, -1.0])
    teacher = gradient_teacher(test_every=2)
    teacher.update(gradient_episodes(teacher, 2, success=True, length=52))  # return 0.49 < 0.5
    assert int(teacher.stage) == 0
    teacher.update(gradient_episodes(teacher, 2, success=True, length=51))  # return 0.5
    assert int(teacher.stage) == 1


def test_gradient_advances_after_the_stage_step_budget_and_stays_at_the_target():
    teacher = gradient_teacher(stages=2, stage_max_steps=1000)
    teacher.update(gradient_episodes(teacher, 10, success=False, length=100))  # 1,000 steps
    assert int(teacher.stage) == 1 and int(teacher.stage_steps) == 0
    for _ in range(5):
        teacher.update(gradient_episodes(teacher, 50, success=True))
    assert int(teacher.stage) == 2 and teacher.t == 1.0


def test_gradient_state_dict_round_trip():
    teacher = gradient_teacher()
    teacher.update(gradient_episodes(teacher, 60, success=True))
    again = GRADIENTGoalProposer([-4.0, -4.0], [12.0, 12.0], torch.zeros(100, 2), torch.zeros(100, 2))
    again.load_state_dict(teacher.state_dict())
    assert int(again.stage) == 1 and int(again._test_count) == 10 and int(again.stage_steps) == 1000
    torch.testing.assert_close(again.stage_goals(), teacher.stage_goals())


@pytest.mark.parametrize("kwargs, message", [
    ({"stages": 0}, "stages must be positive"), ({"noise_std": -0.1}, "noise_std must be >= 0"),
    ({"source": torch.zeros(5, 3)}, r"source must be a \(n >= 1, 2\) point cloud"),
])
def test_gradient_refuses_bad_settings(kwargs, message):
    kwargs = {"source": torch.zeros(5, 2), "target": torch.ones(5, 2), **kwargs}
    with pytest.raises(ValueError, match=message):
        GRADIENTGoalProposer([0.0, 0.0], [1.0, 1.0], **kwargs)


@pytest.mark.parametrize("script", ["train_dicurl", "train_fetch"])
def test_gradient_trains_in_both_recipes(tiny_config, script):
    """method=gradient: the source is where the task starts, the target its desired goals (in a
    maze N(goal, I), as the reference's clouds), and the training episodes reach the stage test."""
    from torchrl_dicurl.trainers import build_run

    run = build_run(tiny_config("method=gradient", "total_steps=300", script=script))
    teacher = run.proposer
    assert isinstance(teacher, GRADIENTGoalProposer) and len(teacher.pair_weights) == 100
    from torchrl_dicurl.envs import gym_envs

    desired = torch.as_tensor(gym_envs(run.eval_env)[0].sample_desired_goals(2000), dtype=torch.float32)
    if script == "train_fetch":
        assert (torch.cdist(teacher.pair_ends, desired).min(-1).values < 0.1).all()  # the target: desired goals
    else:  # one goal, (0, 8): its cloud N(goal, I), clipped to the box
        assert (teacher.pair_ends.mean(0) - desired.mean(0)).norm() < 0.5
        assert teacher.pair_ends.std(0).min() > 0.6
    assert (teacher.pair_starts.mean(0) - teacher.pair_ends.mean(0)).norm() > 0.1
    teacher.test_every, teacher.return_threshold = 1, -2.0  # every episode passes
    teacher._test_returns = torch.zeros(1)
    run.trainer.train()
    assert int(teacher.stage) >= 1


# ---------------------------------------------------------------------------- OUTPACE
def visited(n: int) -> torch.Tensor:
    """Achieved goals of a learner that has explored the start cell [-2, 2]^2."""
    return torch.rand(n, 2) * 4 - 2


def fitted_classifier(epochs: int = 3) -> MetaNMLClassifier:
    """Trained on visits to the start cell against goals at (8, 8); 256 wide: narrower nets take
    too small a step for either label to fit far from the data."""
    torch.manual_seed(0)
    nml = MetaNMLClassifier(2, hidden_dim=256)
    nml.fit(positives=torch.randn(100, 2) * 0.5 + 8.0, negatives=visited(512), epochs=epochs)
    return nml


def test_meta_nml_one_step_adaptation_is_exact():
    """The rank-P form equals one materialised gradient step on each task's weighted loss."""
    import torch.nn.functional as F
    from torch.func import functional_call, grad

    nml = fitted_classifier(epochs=0)
    tasks = nml.tasks(torch.randn(3, 2), torch.tensor([0.0, 1.0, 1.0]))
    points = torch.randn(3, 5, 2)
    fast = nml.adapted_logits(tasks, points)
    params = dict(nml.named_parameters())
    for k in range(3):
        x = torch.cat([tasks.support, tasks.queries[k:k + 1]])
        y = torch.cat([tasks.support_labels, tasks.labels[k:k + 1]])
        w = torch.cat([tasks.support_weights[k], torch.tensor([tasks.query_weight])])

        def loss(p):
            logits = functional_call(nml, p, (x,))
            return (w * F.binary_cross_entropy_with_logits(logits, y, reduction="none")).sum() / w.sum()

        step = grad(loss)(params)
        adapted = {name: value - nml.inner_lr * step[name] for name, value in params.items()}
        slow = functional_call(nml, adapted, (points[k],))
        assert not torch.allclose(slow, nml(points[k]), atol=1e-4)  # the step changed the logits
        torch.testing.assert_close(fast[k], slow, atol=1e-5, rtol=1e-4)


def test_meta_nml_training_lowers_the_meta_loss():
    nml = fitted_classifier(epochs=0)
    queries, labels = torch.cat([visited(32), torch.full((32, 2), 8.0)]), torch.cat([torch.zeros(32), torch.ones(32)])

    def loss() -> float:
        torch.manual_seed(1)  # the same support points
        with torch.no_grad():
            return float(nml.meta_loss(nml.tasks(queries, labels)))

    before = loss()
    nml.fit(nml.train_points[nml.train_labels == 1], nml.train_points[nml.train_labels == 0], epochs=2)
    assert loss() < 0.6 * before and int(nml.fits) == 2


def test_meta_nml_is_uncertain_where_nothing_was_visited():
    nml = fitted_classifier()
    p = nml.nml_probability(torch.tensor([[0.0, 0.0], [1.0, -1.0], [8.0, 8.0], [8.0, -6.0], [-8.0, 8.0]]))
    assert (p[:2] < 0.3).all() and p[2] > 0.7  # visited: near 0; goal-like: near 1
    assert ((p[3:] - 0.5).abs() < 0.1).all()  # unvisited: either label fits, about 0.5


def test_meta_nml_is_confident_along_a_long_visited_corridor():
    """As on the mazes: visits spread along a 16-long corridor, so a task's support points seldom
    lie near its query. With the query down-weighted as the reference does it (1/32), visited
    goals still score near 0; at full weight either label fits them (0.27-0.44 measured)."""
    torch.manual_seed(0)
    nml = MetaNMLClassifier(2, hidden_dim=256)
    negatives = torch.rand(512, 2) * torch.tensor([16.0, 1.0])
    nml.fit(positives=torch.randn(100, 2) * 0.5 + torch.tensor([16.0, 8.0]), negatives=negatives, epochs=3)
    p = nml.nml_probability(torch.tensor([[2.0, 0.5], [8.0, 0.5], [14.0, 0.5], [16.0, 8.0], [8.0, -6.0]]))
    assert (p[:3] < 0.1).all() and p[3] > 0.9  # along the corridor: visited; at the goal: goal-like
    assert abs(p[4] - 0.5) < 0.1  # far from both: uncertain


@pytest.mark.parametrize("name", ["hidden_dim", "inner_lr", "points_per_task", "query_weight", "tasks_per_step"])
def test_meta_nml_refuses_non_positive_settings(name):
    with pytest.raises(ValueError, match=f"{name} must be positive"):
        MetaNMLClassifier(2, **{name: 0})


class OutpaceContext:
    """A refresh context: a pool of trajectories, stored achieved goals in the start cell, desired
    goals at (8, 8) and an AIM potential ``-|ag - g|``."""

    def __init__(self, trajectories: list[torch.Tensor], env_steps: int = 5000):
        self.pool = type("Pool", (), {"episodes": [{"achieved_goal": t} for t in trajectories],
                                      "__len__": lambda self: len(self.episodes)})()
        self.replay_buffer, self.env_steps = [None], env_steps
        self.aim_potential = lambda ag, g: -(ag - g).norm(dim=-1, keepdim=True)

    def sample_stored(self, n: int) -> dict:
        return {"achieved_goal": visited(n)}

    def desired_goals(self, n: int) -> torch.Tensor:
        return torch.full((n, 2), 8.0)


def line(end, steps: int = 40) -> torch.Tensor:
    """A trajectory from the origin to ``end``."""
    return torch.linspace(0, 1, steps)[:, None] * torch.tensor(end)


def outpace_teacher(**kwargs) -> OUTPACEGoalProposer:
    return OUTPACEGoalProposer(2, goal_low=-10.0, goal_high=10.0, max_distance=8.0, distance_threshold=0.5,
                               classifier=MetaNMLClassifier(2, hidden_dim=512), **kwargs)


def test_outpace_selection_prefers_the_unvisited_ends_of_trajectories():
    torch.manual_seed(0)
    teacher = outpace_teacher(n_goals=2, pool_trajectories=4)
    ctx = OutpaceContext([line([1.5, 1.5]), line([-1.5, 1.0]), line([6.0, -6.0]), line([-6.0, 6.0])])
    stats = teacher.refresh(ctx)
    assert int(teacher.classifier.fits) == 1 and "curriculum/outpace_meta_nml_loss" in stats
    assert stats["curriculum/outpace_nml_p_visited"] < 0.3 < 0.7 < stats["curriculum/outpace_nml_p_desired"]
    pool = teacher.pool
    assert len(pool) == 2 and (pool.abs() > 2.5).all()  # out of the start cell, on the two that left it
    assert sorted(torch.sign(pool[:, 0]).tolist()) == [-1.0, 1.0]


def test_outpace_repeats_a_short_pool_and_keeps_the_best_trajectorys_goal():
    """As the reference's pad(): 2 trajectories repeated to 10, the 3 best are copies of one."""
    torch.manual_seed(0)
    teacher = outpace_teacher(n_goals=3, pool_trajectories=10)
    stats = teacher.refresh(OutpaceContext([line([1.0, 1.0]), line([-6.0, 6.0]), line([0.1, 0.1])]))
    assert stats["curriculum/outpace_trajectories"] == 2  # the last one did not move
    pool = teacher.pool
    assert (pool == pool[0]).all() and pool[0, 0] < -2.5 and pool[0, 1] > 2.5  # one point of the far trajectory


def test_outpace_cost_weighs_the_temporal_distance_by_d_one_minus_gamma_over_l():
    teacher = outpace_teacher(gamma=0.99, L=50.0)
    assert teacher.aim_weight == pytest.approx(8.0 * 0.01 / 50)
    cost = outpace_cost(torch.tensor([0.5, 0.5, 0.05]), torch.tensor([1.0, 3.0, 5.0]), teacher.aim_weight)
    assert cost[1] < cost[0]  # equal uncertainty: the farther goal wins the tie
    assert cost[2] > cost[0]  # the uncertainty term outweighs the temporal distance


def test_outpace_trains_its_classifier_every_3000_steps():
    torch.manual_seed(0)
    teacher = OUTPACEGoalProposer(2, goal_low=-10.0, goal_high=10.0, max_distance=8.0, distance_threshold=0.5,
                                  classifier=MetaNMLClassifier(2, hidden_dim=16))  # the schedule, not the fit
    trajectories = [line([-6.0, 6.0])]
    teacher.refresh(OutpaceContext(trajectories, env_steps=2000))
    teacher.refresh(OutpaceContext(trajectories, env_steps=4000))
    assert int(teacher.classifier.fits) == 1
    teacher.refresh(OutpaceContext(trajectories, env_steps=5000))
    assert int(teacher.classifier.fits) == 2 and int(teacher.last_fit_step) == 5000
    # refreshes come every 20 episodes, not on the 3,000 grid: a late fit keeps the grid's pace
    teacher.refresh(OutpaceContext(trajectories, env_steps=9000))
    assert int(teacher.classifier.fits) == 3 and int(teacher.last_fit_step) == 8000
    teacher.refresh(OutpaceContext(trajectories, env_steps=11000))
    assert int(teacher.classifier.fits) == 4


def test_outpace_draws_again_where_the_goal_is_already_achieved():
    torch.manual_seed(0)
    teacher = outpace_teacher(noise_std=0.0)
    teacher.set_pool(torch.tensor([[0.0, 0.0], [5.0, 5.0]]))
    goals = teacher.propose(torch.zeros(500, 2), achieved_goal=torch.zeros(500, 2))
    assert (goals == 5.0).all(-1).float().mean() > 0.98  # 10 draws: (1/2)^10 keep the achieved one
    assert (teacher.propose(torch.zeros(500, 2)) == 0.0).all(-1).float().mean() > 0.4  # no achieved goal: no check


def test_outpace_residual_walk_chooses_uncertain_candidates():
    torch.manual_seed(0)
    teacher = outpace_teacher()
    candidates = torch.cat([visited(5), torch.tensor([[-7.0, 7.0]]).expand(5, 2)])[None].expand(300, -1, -1)
    assert (teacher.choose_residual_goal(candidates) == candidates[:, 0]).all()  # untrained: the first draw
    teacher.refresh(OutpaceContext([line([-6.0, 6.0])]))
    chosen = teacher.choose_residual_goal(candidates)
    assert chosen.shape == (300, 2) and (chosen == torch.tensor([-7.0, 7.0])).all(-1).all()  # p_NML >= 0.4 only
    only_visited = visited(10)[None].expand(300, -1, -1)  # none qualifies: the bound is lowered
    chosen = teacher.choose_residual_goal(only_visited)
    assert len({tuple(g) for g in chosen.tolist()}) > 1  # still a softmax draw, not one argmax


def test_outpace_state_dict_round_trip():
    torch.manual_seed(0)
    teacher = outpace_teacher()
    teacher.refresh(OutpaceContext([line([-6.0, 6.0]), line([6.0, -6.0])]))
    again = outpace_teacher()
    again.load_state_dict(teacher.state_dict())
    torch.testing.assert_close(again.pool, teacher.pool)
    assert int(again.classifier.fits) == 1 and int(again.last_fit_step) == 5000
    queries = torch.randn(20, 2) * 5
    torch.manual_seed(1)
    expected = teacher.classifier.nml_probability(queries)
    torch.manual_seed(1)
    torch.testing.assert_close(again.classifier.nml_probability(queries), expected)
    assert again.classifier.optimizer.state_dict()["state"]


def test_outpace_refuses_a_refresh_without_the_aim_potential():
    ctx = OutpaceContext([line([-6.0, 6.0])])
    ctx.aim_potential = None
    with pytest.raises(ValueError, match="OUTPACE needs the AIM potential"):
        outpace_teacher().refresh(ctx)


def test_the_nml_residual_walk_is_outpaces_and_reaches_the_transform(tiny_config):
    from torchrl_dicurl.trainers import build_run, compose_config

    with pytest.raises(ValueError, match="residual_goal_choice=nml is OUTPACE's residual walk"):
        compose_config("train_dicurl", ["method=uniform", "curriculum.residual_goal_choice=nml"])
    run = build_run(tiny_config("method=outpace", "curriculum.residual_goal_choice=nml"))
    residual = run.train_env.transform[-1]
    assert residual.choose_fn == run.proposer.choose_residual_goal and residual.candidates == 10


@pytest.mark.parametrize("script", ["train_dicurl", "train_fetch"])
def test_outpace_trains_in_both_recipes(tiny_config, script):
    """method=outpace: the run trains the AIM potential the cost reads, and refreshes fill the pool."""
    from torchrl_dicurl.trainers import build_run

    run = build_run(tiny_config("method=outpace", "total_steps=300", script=script))
    teacher = run.proposer
    assert isinstance(teacher, OUTPACEGoalProposer) and run.aim_loss is not None
    teacher.classifier = MetaNMLClassifier(teacher.goal_dim, hidden_dim=32)  # the default 2 x 2048 is slow here
    teacher.refresh_every, teacher.min_movement = 1, 0.0
    run.trainer.train()
    assert int(teacher.classifier.fits) == 1 and len(teacher.pool) == teacher.n_goals
