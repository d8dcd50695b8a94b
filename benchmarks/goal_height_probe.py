"""Why does a Fetch curriculum stay on the table? Eq. 11's steering terms against a goal's height.

Eq. 11 trains DiCuRL's denoiser with three terms: ``xi_d L_d`` pulls its goals towards the
stored achieved goals, and ``- xi_q Q(s, g_0) - xi_r r(g_0, g_d)`` pushes them where the agent's
critic and the AIM reward are high. On FetchPickAndPlace a goal more than the success radius
above the table asks the agent to lift the object (issue #21). This script loads a run's newest
whole checkpoint (:func:`~torchrl_dicurl.viz.runs.load_run`: built in a scratch folder, so the
run itself is not touched and may still be going) and reports, on the stored transitions whose
task goal is lifted:

* for goals at the task goal's x, y and heights from the table up, the critic's
  ``Q(s, g, pi(s, g))``, the AIM term ``r(g, g_d)`` and their weighted sum ``xi_q Q + xi_r r``
  (what the two steering terms maximise): the height where the sum peaks is where they push;
* the share above the bar of the newest stored achieved goals (the targets ``L_d`` denoises
  towards, and the goals HER relabels with: how often the object is in the air at all), of
  the diffusion model's own goals for the lifted-goal states, and of its goals for the recent
  states whose object is in the air (held, as after a grasped start): whether it proposes goals
  up where the object is up.

    python benchmarks/goal_height_probe.py runs/FetchPickAndPlace/dicurl/seed0 --heights 0,0.05,0.1,0.2,0.3,0.45
"""
from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

import torch

from torchrl_dicurl.viz.runs import load_run, load_summary
from curriculum_lift import table_and_radius  # benchmarks/ holds scripts, not a package

LOGGER = logging.getLogger(__name__)


def newest(replay_buffer, n: int):
    """The ``n`` newest stored transitions (or all), also once the ring buffer has wrapped round."""
    count = min(n, len(replay_buffer))
    end = replay_buffer.write_count  # checkpointed with the writer
    return replay_buffer.storage[torch.arange(end - count, end) % replay_buffer.storage.max_size]


@torch.no_grad()
def probe(run, heights: Sequence[float], table_z: float, above: float, max_rows: int = 4096) -> dict:
    """Eq. 11's steering terms by goal height on the stored transitions with a lifted task goal.

    Args:
        run: a resumed DiCuRL Fetch run.
        heights: goal heights above the table, in metres.
        table_z: the table surface's z; above: the bar (the success radius).
        max_rows: the newest stored transitions read at most.

    Returns:
        ``env_steps``, ``recent`` (transitions read) and ``rows`` (those with a lifted task
        goal), ``by_height`` (one dict per height: ``height``, ``q``, ``aim``, ``steering``),
        ``stored_share_high`` (of the recent achieved goals), ``diffusion_share_high`` and
        ``diffusion_share_high_held`` (of the diffusion's goals for the recent states whose
        achieved goal is above the bar; NaN without any).
    """
    loss = run.proposer.training_step.loss
    recent = newest(run.replay_buffer, max_rows)
    lifted = recent[recent["task_goal"][:, 2] > table_z + above]  # the env's own goal
    if not len(lifted):
        raise ValueError("no stored transition has a lifted task goal")
    # the AIM term scores against the goal the loss reads (the task goal with curriculum.aim_goal=task)
    state, aim_goal = lifted[loss.tensor_keys.observation], lifted[loss.tensor_keys.task_goal]
    task_goal = lifted["task_goal"]
    by_height = []
    for height in heights:
        goal = task_goal.clone()
        goal[:, 2] = table_z + height
        q = loss.q_value(lifted, state, goal).mean().item()
        aim = loss.aim_loss.reward(goal, aim_goal, scale=loss.aim_scale).mean().item()
        by_height.append({"height": height, "q": q, "aim": aim, "steering": loss.xi_q * q + loss.xi_r * aim})
    up = recent[loss.tensor_keys.achieved_goal][:, 2] > table_z + above
    held = recent[up]
    return {
        "env_steps": run.trainer.collected_frames, "recent": len(recent), "rows": len(lifted), "by_height": by_height,
        "stored_share_high": up.float().mean().item(),
        "diffusion_share_high": _share_generated_high(run, state, table_z + above),
        "diffusion_share_high_held": _share_generated_high(run, held[loss.tensor_keys.observation], table_z + above),
    }


def _share_generated_high(run, states: torch.Tensor, bar: float) -> float:
    """The share of the diffusion model's goals for ``states`` whose z is above ``bar`` (NaN without states)."""
    if not len(states):
        return float("nan")
    return (run.diffusion.sample(states, keep_graph=False)[:, 2] > bar).float().mean().item()


def markdown(name: str, result: dict, above: float) -> str:
    """One run's probe as a markdown table and two lines."""
    bar = f"{100 * above:.0f} cm"
    lines = [f"{name}, {result['env_steps']} env steps, {result['rows']} stored transitions with a task goal "
             f"more than {bar} up:", "",
             "| goal height (cm) | Q | AIM term | xi_q Q + xi_r r |", "|---:|---:|---:|---:|"]
    lines += [f"| {100 * r['height']:.0f} | {r['q']:.3f} | {r['aim']:.3f} | {r['steering']:.3f} |"
              for r in result["by_height"]]
    lines += ["", f"- the newest {result['recent']} stored achieved goals (L_d's targets, HER's goals) more than {bar} "
              f"up: {result['stored_share_high']:.4f}",
              f"- the diffusion model's goals for the same states more than {bar} up: "
              f"{result['diffusion_share_high']:.3f}",
              f"- the diffusion model's goals for the recent states whose object is more than {bar} up: "
              f"{result['diffusion_share_high_held']:.3f}"]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> str:
    """Probes the run named in ``argv``; logs (and returns) the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--heights", default="0,0.05,0.1,0.15,0.2,0.3,0.45", help="metres above the table")
    parser.add_argument("--max-rows", type=int, default=4096, help="newest stored transitions read")
    args = parser.parse_args(argv)
    heights = [float(h) for h in args.heights.split(",")]
    summary = load_summary(args.run_dir)
    if not summary["env"].startswith("Fetch") or summary["method"] not in ("dicurl", "dicurl_st"):
        parser.error(f"{args.run_dir} is not a DiCuRL Fetch run")
    table_z, above = table_and_radius(summary["env"])
    with load_run(args.run_dir) as run:
        text = markdown(args.run_dir.parent.name, probe(run, heights, table_z, above, args.max_rows), above)
    LOGGER.info("%s", text)
    return text


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
