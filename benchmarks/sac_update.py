"""One SAC update of the library against the same update written in plain PyTorch, side by side.

Both updates train networks of the same sizes on the same batch in this one process, timed
interleaved (``--repeats`` rounds of ``--steps`` updates each, alternating), at one thread:

* ``library``: what a run does per optimisation step: TorchRL's ``SACLoss`` as built by
  :func:`torchrl_dicurl.trainers.build_run` for the mazes (twin critics, learned clamped
  temperature, scaled inputs), the three losses summed, backward, the run's Adam step, the
  soft target update;
* ``pure_torch``: the same SAC (actor, twin critics and their targets, temperature, the same
  forward passes: policy on ``s`` and ``s'``, both critics on ``(s, a)``, ``(s, pi(s))`` and
  the targets on ``(s', pi(s'))``) written with ``nn.Linear`` and tensors only, its critics
  stacked and evaluated with one batched matmul per layer, fused Adam.

The ratio ``library / pure_torch`` is the issue's ``update_ratio_vs_pure_torch``.

    python benchmarks/sac_update.py --output benchmarks/results/sac_update.json
    python benchmarks/sac_update.py agent.hidden_dim=512 agent.batch_size=512   # authors' sizes
"""
from __future__ import annotations

import argparse
import logging
import math
import statistics
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from torchrl_dicurl.trainers import build_run, compose_config
from reporting import report  # benchmarks/ holds scripts, not a package

LOGGER = logging.getLogger(__name__)
GRID = ("agent.hidden_dim=256", "agent.batch_size=256")


# ---------------------------------------------------------------------------- pure PyTorch SAC
class StackedMLP(nn.Module):
    """``n`` ReLU MLPs of one shape evaluated together: one ``baddbmm`` per layer."""

    def __init__(self, n: int, sizes: list[int]) -> None:
        super().__init__()
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1 / math.sqrt(fan_in)
            self.weights.append(nn.Parameter(torch.empty(n, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, x: Tensor) -> Tensor:
        x = x.expand(self.weights[0].shape[0], *x.shape)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < len(self.weights) - 1:
                x = torch.relu(x)
        return x.squeeze(-1)


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(fan_in, fan_out), nn.ReLU()]
    return nn.Sequential(*layers[:-1])


class PureSAC(nn.Module):
    """SAC with twin critics and a learned temperature, tensors only."""

    def __init__(self, obs_dim: int, goal_dim: int, act_dim: int, hidden: int, layers: int, *,
                 gamma: float, tau: float, scale: tuple[Tensor, Tensor]) -> None:
        super().__init__()
        self.actor = mlp([obs_dim + goal_dim, *[hidden] * layers, 2 * act_dim])
        self.critics = StackedMLP(2, [obs_dim + goal_dim + act_dim, *[hidden] * layers, 1])
        self.target = StackedMLP(2, [obs_dim + goal_dim + act_dim, *[hidden] * layers, 1])
        self.target.load_state_dict(self.critics.state_dict())
        self.target.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(0.3)))
        self.register_buffer("loc", scale[0])
        self.register_buffer("scale", scale[1])
        self.gamma, self.tau, self.target_entropy = gamma, tau, -float(act_dim)
        self.optimizer = torch.optim.Adam(
            [*self.actor.parameters(), *self.critics.parameters(), self.log_alpha], lr=3e-4, fused=True)

    def policy(self, x: Tensor) -> tuple[Tensor, Tensor]:
        loc, log_scale = self.actor(x).chunk(2, -1)
        scale = nn.functional.softplus(log_scale) + 1e-4
        u = loc + scale * torch.randn_like(loc)
        action = torch.tanh(u)
        log_prob = (-((u - loc) / scale) ** 2 / 2 - scale.log() - math.log(math.sqrt(2 * math.pi))
                    - 2 * (math.log(2) - u - nn.functional.softplus(-2 * u))).sum(-1)
        return action, log_prob

    def update(self, s: Tensor, a: Tensor, r: Tensor, s2: Tensor, done: Tensor) -> None:
        s, s2 = (s - self.loc) / self.scale, (s2 - self.loc) / self.scale
        alpha = self.log_alpha.exp().clamp(0.001, 0.5)
        with torch.no_grad():
            a2, logp2 = self.policy(s2)
            q_next = self.target(torch.cat([s2, a2], -1)).min(0).values - alpha * logp2
            target = r + self.gamma * (~done) * q_next
        q = self.critics(torch.cat([s, a], -1))
        loss_q = 0.5 * ((q - target) ** 2).sum(0).mean()
        a_new, logp = self.policy(s)
        params = [p.detach() for p in (*self.critics.weights, *self.critics.biases)]
        x = torch.cat([s, a_new], -1).expand(2, *s.shape[:-1], -1)
        n = len(params) // 2
        for i, (w, b) in enumerate(zip(params[:n], params[n:])):
            x = torch.baddbmm(b, x, w)
            if i < n - 1:
                x = torch.relu(x)
        loss_actor = (alpha.detach() * logp - x.squeeze(-1).min(0).values).mean()
        loss_alpha = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.optimizer.zero_grad(set_to_none=True)
        (loss_q + loss_actor + loss_alpha).backward()
        self.optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(list(self.target.parameters()), list(self.critics.parameters()), self.tau)


# ---------------------------------------------------------------------------- timing
def library_step(run, batch: TensorDictBase) -> None:
    """One optimisation step exactly as the run's Trainer does it."""
    trainer = run.trainer
    trainer.optimization_stepper.step(trainer, batch.clone(False))
    trainer._post_optim_hook()  # the soft target update


def make_batch(run, batch_size: int) -> TensorDictBase:
    """A replay batch of the run's own layout, from a short random rollout."""
    env = run.train_env
    rollout = env.rollout(batch_size, break_when_any_done=False)
    return rollout.reshape(-1)[:batch_size]


def time_steps(step, n: int) -> float:
    """Seconds per step over ``n`` steps."""
    start = time.perf_counter()
    for _ in range(n):
        step()
    return (time.perf_counter() - start) / n


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="updates per timed round")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved rounds of each")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--output", type=Path, default=None, help="write the result as JSON")
    parser.add_argument("overrides", nargs="*", default=list(GRID))
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = compose_config("train_dicurl", ["method=sac", f"output_dir={tmp}", *args.overrides])
        run = build_run(cfg)
        batch = make_batch(run, run.cfg.agent.batch_size)
        pure = pure_sac_like(run)
        s, a, r = batch["observation"], batch["action"], batch["next", "reward"].squeeze(-1)
        s = torch.cat([s, batch["desired_goal"]], -1)
        s2 = torch.cat([batch["next", "observation"], batch["next", "desired_goal"]], -1)
        done = batch["next", "terminated"].squeeze(-1)
        steps = {"library": lambda: library_step(run, batch), "pure_torch": lambda: pure.update(s, a, r, s2, done)}
        for step in steps.values():  # warm-up
            time_steps(step, 20)
        times: dict[str, list[float]] = {name: [] for name in steps}
        for _ in range(args.repeats):
            for name, step in steps.items():
                times[name].append(time_steps(step, args.steps))
    ms = {name: 1000 * statistics.median(t) for name, t in times.items()}
    result = {
        "update_ratio_vs_pure_torch": round(ms["library"] / ms["pure_torch"], 3),
        "library_ms_per_update": round(ms["library"], 3),
        "pure_torch_ms_per_update": round(ms["pure_torch"], 3),
        "rounds_ms": {name: [round(1000 * x, 3) for x in t] for name, t in times.items()},
        "overrides": args.overrides, "threads": args.threads, "steps": args.steps, "repeats": args.repeats,
    }
    return report(result, args.output)


def pure_sac_like(run) -> PureSAC:
    """A :class:`PureSAC` with the run's sizes, discount and target rate; its input map costs
    what the run's input scaling costs (identity values: the timing is what matters)."""
    cfg, td = run.cfg.agent, run.train_env.reset()
    obs_dim, goal_dim = td["observation"].shape[-1], td["desired_goal"].shape[-1]
    act_dim = run.train_env.action_spec.shape[-1]
    loc, scale = torch.zeros(obs_dim + goal_dim), torch.ones(obs_dim + goal_dim)
    return PureSAC(obs_dim, goal_dim, act_dim, cfg.hidden_dim, cfg.num_layers, gamma=cfg.gamma, tau=cfg.tau,
                   scale=(loc, scale))


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
