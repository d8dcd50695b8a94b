"""Does OUTPACE's meta-NML classifier tell visited goals from unvisited ones on the N? (a one-off probe)

Reads a run's newest checkpoint and scores a grid of goals with its classifier, as trained and at
other query weights, then fits fresh classifiers on the same training set at query weights 1 and
1/32 (the reference's). Mean ``p_NML`` by region: visited (within 0.5 of a negative), unvisited
(over 2 from every training point), target (within 0.5 of a positive).

    python benchmarks/results/pointnmaze_teachers_cpu/outpace_nml_probe.py <run dir>
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
import torch

from torchrl_dicurl.envs import gym_unwrapped
from torchrl_dicurl.viz.maps import goal_grid
from torchrl_dicurl.viz.runs import load_run
from torchrl_dicurl.modules.meta_nml import MetaNMLClassifier


def regions_of(grid: torch.Tensor, negatives: torch.Tensor, positives: torch.Tensor) -> dict[str, torch.Tensor]:
    d_neg = torch.cdist(grid, negatives).min(-1).values
    d_pos = torch.cdist(grid, positives).min(-1).values
    return {"visited": d_neg < 0.5, "unvisited": (d_neg > 2) & (d_pos > 2), "target": d_pos < 0.5}


def report(name: str, classifier: MetaNMLClassifier, grid: torch.Tensor, regions: dict[str, torch.Tensor]) -> None:
    p = classifier.nml_probability(grid)
    print(f"{name:58s}", "  ".join(f"{k} {float(p[m].mean()):.3f}" for k, m in regions.items()))


def main(run_dir: str) -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    with load_run(run_dir) as run:
        X, Y = goal_grid(gym_unwrapped(run.train_env).maze, 40)
        grid = torch.tensor(np.stack([X.ravel(), Y.ravel()], -1), dtype=torch.float32)
        classifier = run.proposer.classifier
    labels = classifier.train_labels
    negatives, positives = classifier.train_points[labels == 0], classifier.train_points[labels == 1]
    regions = regions_of(grid, negatives, positives)
    print({k: int(v.sum()) for k, v in regions.items()}, "grid goals;", len(negatives), "negatives,", len(positives), "positives")
    for weight in (1.0, 1 / math.ceil(len(labels) / classifier.points_per_task), 1 / 32):
        classifier.query_weight = weight  # 1.0: what the runs before 2026-12-22 had
        report(f"the run's classifier, scored at query weight {weight:.3f}", classifier, grid, regions)
    for weight in (1.0, 1 / 32):
        fresh = MetaNMLClassifier(2, query_weight=weight)
        start = time.time()
        loss = fresh.fit(positives, negatives, epochs=3)
        report(f"fresh, fitted 3 epochs at query weight {weight:.3f} ({time.time() - start:.0f} s, loss {loss:.3f})",
               fresh, grid, regions)


if __name__ == "__main__":
    main(sys.argv[1])
