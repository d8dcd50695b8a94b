"""The teacher of docs/curriculum.md, run from the page itself: it learns, checkpoints, plugs in.

The code blocks are read from the page, so the page cannot drift from what is tested.
"""
from __future__ import annotations

import multiprocessing
import re
from pathlib import Path

import pytest
import torch
from torchrl.envs import ParallelEnv

from torchrl_dicurl.curriculum import EpisodeFeedback
from torchrl_dicurl.envs import make_env
from torchrl_dicurl.transforms import CurriculumGoalTransform

PAGE = Path(__file__).resolve().parents[1] / "docs" / "curriculum.md"


def code_block(containing: str) -> str:
    """The one ```python block of the page that contains ``containing``."""
    blocks = [b for b in re.findall(r"```python\n(.*?)```", PAGE.read_text(), re.S) if containing in b]
    assert len(blocks) == 1, f"expected one python block with {containing!r} in {PAGE.name}, found {len(blocks)}"
    return blocks[0]


TEACHER = code_block("class InterpolationTeacher(GoalProposer)")
LOOP = code_block("for batch in collector:")


def teacher_class() -> type:
    namespace: dict = {}
    exec(compile(TEACHER, str(PAGE), "exec"), namespace)
    return namespace["InterpolationTeacher"]


def feedback(success: list[bool]) -> EpisodeFeedback:
    """Feedback rows with the given success flags (the teacher reads nothing else)."""
    n = len(success)
    fb = EpisodeFeedback.empty(goal_dim=2, obs_dim=2)
    fb = EpisodeFeedback(**{name: torch.zeros(n, *value.shape[1:], dtype=value.dtype)
                            for name, value in fb.items()}, batch_size=[n])
    fb.success = torch.tensor(success)
    return fb


START = torch.tensor([[0.0, 0.0], [1.0, 1.0]])
TASK = torch.tensor([[4.0, 0.0], [1.0, 5.0]])


def test_the_page_teacher_is_about_twenty_lines():
    lines = [line for line in TEACHER.splitlines() if line.strip() and not line.strip().startswith("#")]
    docstring = TEACHER.split('"""')[1].count("\n") + 1
    assert len(lines) - docstring <= 22


def test_goals_move_toward_the_task_goal_after_successes_only():
    teacher = teacher_class()(step=0.25, target=0.5, window=4)
    torch.testing.assert_close(teacher.propose(TASK, START), START)  # alpha 0: where the episode starts
    torch.testing.assert_close(teacher.propose(TASK), TASK)  # no achieved goal: the task goal
    teacher.update(feedback([True, False]))
    assert float(teacher.alpha) == 0  # half a window: no decision yet
    metrics = teacher.update(feedback([True, False]))  # the window: 2 of 4 reached, target 0.5
    assert metrics == {"curriculum/alpha": 0.25}
    torch.testing.assert_close(teacher.propose(TASK, START), START + 0.25 * (TASK - START))
    for _ in range(3):  # failures: the goals stay where they are
        teacher.update(feedback([False, False, True, False]))
    assert float(teacher.alpha) == 0.25
    for _ in range(5):  # successes: one step a window, up to the task goal and no further
        teacher.update(feedback([True] * 4))
    assert float(teacher.alpha) == 1.0
    torch.testing.assert_close(teacher.propose(TASK, START), TASK)


def test_windows_count_episodes_not_batches():
    teacher = teacher_class()(step=0.25, target=1.0, window=2)
    teacher.update(feedback([True] * 5))  # one batch, two full windows and one episode over
    assert float(teacher.alpha) == 0.5 and teacher.tally.tolist() == [1.0, 1.0]
    teacher.update(feedback([False]))  # closes the third window: 1 of 2, below the target
    assert float(teacher.alpha) == 0.5 and teacher.tally.tolist() == [0.0, 0.0]
    assert teacher.update(feedback([])) == {"curriculum/alpha": 0.5}


def test_distance_to_the_task_goal_shrinks_window_by_window():
    teacher = teacher_class()()  # the page's defaults: step 0.1, target 0.8, window 10
    distances = []
    for _ in range(4):
        distances.append(float((teacher.propose(TASK, START) - TASK).norm(dim=-1).mean()))
        teacher.update(feedback([True] * 8 + [False] * 2))  # 80 %: exactly the target
    assert distances == sorted(distances, reverse=True) and distances[-1] < distances[0]
    assert float(teacher.alpha) == pytest.approx(0.4)


def test_the_page_teacher_checkpoints_mid_window():
    cls = teacher_class()
    teacher = cls(step=0.5, target=1.0, window=4)
    teacher.update(feedback([True] * 4))
    teacher.update(feedback([True] * 3))  # 3 of the next window's 4
    restored = cls(step=0.5, target=1.0, window=4)
    restored.load_state_dict(teacher.state_dict())
    for t in (teacher, restored):
        t.update(feedback([True]))
    assert float(restored.alpha) == float(teacher.alpha) == 1.0


def test_the_page_loop_feeds_the_teacher_from_a_fetch_collector(capsys):
    torch.manual_seed(0)
    namespace: dict = {}
    exec(compile(TEACHER + "\n" + LOOP, str(PAGE), "exec"), namespace)
    teacher, hook = namespace["teacher"], namespace["hook"]
    assert hook.pool.episodes_finished == 10  # 500 steps of 50-step episodes: two windows of 5
    assert teacher.tally.tolist() == [0.0, 0.0]  # both windows closed, none half-counted
    # at alpha 0 every goal is where the object starts: the first window is reached, even at random
    assert float(teacher.alpha) in (pytest.approx(0.1), pytest.approx(0.2))
    assert capsys.readouterr().out.strip() == f"{float(teacher.alpha)}"
    assert len(namespace["replay_buffer"]) == 500


def make_fetch_env(teacher):
    return make_env("FetchPush").append_transform(
        CurriculumGoalTransform(teacher, distance_threshold=0.05, terminate_on_success=False))


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="workers need fork here")
def test_parallel_env_workers_propose_with_the_alpha_update_raised():
    # what the page says ParallelEnv workers may read: a shared buffer, written in place
    teacher = teacher_class()(step=0.5, target=1.0, window=1)
    teacher.share_memory()
    env = ParallelEnv(2, make_fetch_env, create_env_kwargs=[{"teacher": teacher} for _ in range(2)],
                      mp_start_method="fork")
    try:
        env.set_seed(0)
        td = env.reset()
        torch.testing.assert_close(td["desired_goal"], td["achieved_goal"])  # alpha 0
        teacher.update(feedback([True]))  # main process
        td = env.reset()
        torch.testing.assert_close(td["desired_goal"], (td["achieved_goal"] + td["task_goal"]) / 2)
    finally:
        env.close()
