"""Configuration of a DiCuRL training run (paper Algorithm 2).

One dataclass holds every setting with the authors' value as its default (see
``shared/REFERENCE.md``, "DiCuRL as the authors ran it"). The Hydra example script registers
it as a structured config, so ``python examples/train_dicurl.py env=PointNMaze seed=3`` works
without a second copy of the defaults in YAML.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

METHODS = ("dicurl", "dicurl_st", "sac", "sac_random_start")
"""Training variants: DiCuRL, its s_T strategy (Supp. B), plain SAC from the fixed start,
plain SAC from a random feasible start (Fig. 5). The ablations of Fig. 4 are
``method=dicurl xi_q=0`` (no Q) and ``method=dicurl xi_r=0`` (no AIM)."""


@dataclass
class DiCuRLConfig:
    """All settings of one run. Defaults follow the authors' maze runs.

    Attributes are grouped by the part of Algorithm 2 they configure; each one is a Hydra
    override of the same name (``total_steps=200000``).
    """

    # run
    env: str = "PointUMaze"
    method: str = "dicurl"
    seed: int = 0
    total_steps: int = 100_000
    output_dir: str = "outputs/dicurl"
    device: str = "cpu"
    num_threads: int | None = None  # torch intra-op threads; 1 lets seeds run side by side
    progress_bar: bool = True
    logger: str = "csv"  # csv | tensorboard | wandb
    checkpoint_every_steps: int = 5_000
    resume: bool = True

    # SAC (actor and twin critics 3 x 512 ReLU, one update per env step)
    hidden_dim: int = 512
    num_layers: int = 3
    scale_inputs: bool = True  # SAC and AIM see positions and goals scaled by the maze box, as the authors
    batch_size: int = 512
    lr: float = 1e-4
    gamma: float = 0.99
    tau: float = 0.01
    alpha_init: float = 0.3
    init_random_steps: int = 2_000
    frames_per_batch: int = 100
    updates_per_step: float = 1.0
    buffer_capacity: int = 1_000_000
    her_ratio: float = 0.8
    reward: str = "aim"  # aim | sparse

    # AIM potential (Eq. 4)
    aim_every_steps: int = 1_000
    aim_iterations: int = 10
    aim_batch_size: int = 512
    aim_lr: float = 1e-4
    aim_lambda: float | None = None  # None: 25, or 50 on PointSpiralMaze
    aim_reward_normalization: str = "max"  # max (authors, rewards <= 0) | mean
    aim_buffer_capacity: int | None = None  # recent transitions the AIM trains on; None: 10k (20k Spiral); 0: SAC's buffer

    # goal diffusion (Eq. 5-11) and selection (Eq. 12)
    diffusion_steps: int = 10
    denoiser_hidden_dim: int = 256
    diffusion_lr: float = 3e-4
    curriculum_every_episodes: int = 25
    curriculum_iterations: int = 300
    curriculum_batch_size: int = 700
    pool_trajectories: int = 700
    n_desired_goals: int = 100
    curriculum_goal_noise: float = 0.5
    selection_cost: str = "spread"  # spread | distance
    xi_d: float = 1.0
    xi_q: float = 10.0
    xi_r: float = 1.0

    # evaluation (10 deterministic episodes on the true desired goal every 1000 steps)
    eval_every_steps: int = 1_000
    eval_episodes: int = 10
    stop_at_success: float | None = None  # e.g. 1.0: end the run at the first such evaluation

    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.reward not in ("aim", "sparse"):
            raise ValueError(f"reward must be 'aim' or 'sparse', got {self.reward!r}")
        if self.logger not in ("csv", "tensorboard", "wandb"):
            raise ValueError(
                f"logger must be 'csv', 'tensorboard' or 'wandb', got {self.logger!r}"
            )
        for name in ("total_steps", "batch_size", "frames_per_batch", "eval_episodes"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    @property
    def uses_curriculum(self) -> bool:
        """Whether a diffusion proposer rewrites the training goals."""
        return self.method in ("dicurl", "dicurl_st")

    @property
    def resolved_aim_buffer_capacity(self) -> int:
        """The AIM's own buffer of recent transitions: the authors kept 20,000 on the spiral
        maze, 10,000 elsewhere (0: the AIM samples SAC's whole buffer)."""
        if self.aim_buffer_capacity is not None:
            return self.aim_buffer_capacity
        return 20_000 if "Spiral" in self.env else 10_000

    @property
    def resolved_aim_lambda(self) -> float:
        """The AIM smoothness weight: the authors used 50 on the spiral maze, 25 elsewhere."""
        if self.aim_lambda is not None:
            return self.aim_lambda
        return 50.0 if "Spiral" in self.env else 25.0
