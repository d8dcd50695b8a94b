"""The meta-learned conditional NML classifier OUTPACE scores goals with.

Meta-NML comes from Li, Gupta, Reddy, Pong, Zhou, Yu, Levine, *MURAL: Meta-Learning
Uncertainty-Aware Rewards for Outcome-Driven Reinforcement Learning*, ICML 2021; OUTPACE (Cho,
Lee, Kim, ICLR 2023) uses it with the settings of ``../shared/BASELINES.md`` section 4.1 (c).
A binary classifier ``p(y | x)`` is trained so that **one gradient step** on a task's points
fits them: a task is a query point ``q`` with a proposed label ``y`` and support points of
the training set, each weighted by ``exp(-2.3 |x - q| / distance_scale)`` (the query by
``query_weight``). The conditional NML probability of ``q`` is

    p_NML(1 | q) = p_1(1 | q) / (p_0(0 | q) + p_1(1 | q)),

with ``p_y`` the classifier after one step on the task ``(q, y)``: near training points of one
label the step cannot overturn it (``p_NML`` near 0 or 1), far from every training point either
label is fitted as easily (``p_NML`` near 0.5): the classifier's uncertainty.

One step of weighted binary cross-entropy changes an MLP's layer ``l`` by
``-lr sum_i c_i delta_{l,i} a_{l-1,i}^T``, with ``a_{l-1,i}`` the layer's input at point ``i``,
``delta_{l,i}`` the back-propagated unit output error and ``c_i = w_i (sigma(z_i) - y_i) / sum w``.
:meth:`MetaNMLClassifier.adapted_logits` evaluates the adapted network through that rank-``P``
form, without materialising one copy of the weights per task (the reference loops over query
points on a 4.2M-parameter network). It is exact, and differentiable: meta-training
back-propagates through it (second-order MAML, as the reference).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["MetaNMLClassifier", "NMLTasks"]

DISTANCE_RATE = 2.3
"""The reference's weight ``exp(-2.3 d / threshold)``: a point at the threshold weighs 0.1."""


class NMLTasks(NamedTuple):
    """A batch of ``n`` tasks on ``P`` shared support points: ``queries`` ``(n, d)`` with their
    proposed ``labels`` ``(n,)`` (0 or 1), the ``support`` points ``(P, d)`` with their
    ``support_labels`` ``(P,)``, each support point's weight in each task, ``support_weights``
    ``(n, P)``, and the query's weight in its own task, ``query_weight``."""

    queries: Tensor
    labels: Tensor
    support: Tensor
    support_labels: Tensor
    support_weights: Tensor
    query_weight: float


class MetaNMLClassifier(nn.Module):
    """A ReLU MLP classifier meta-trained for one-step adaptation, and its NML probabilities.

    The training set (:meth:`fit`'s positives and negatives) is kept in buffers, so the
    classifier checkpoints with ``state_dict()``; its Adam state is extra state.

    Args:
        in_dim: input size (the goal dimension).
        hidden_dim: hidden width (OUTPACE: 2048).
        layers: hidden layers (OUTPACE: 2).

    Keyword Args:
        inner_lr: the adaptation step's learning rate (0.01).
        lr: meta learning rate (Adam, 1e-3).
        points_per_task: support points of a task (64), half of each label when both exist.
        distance_scale: ``dist_weight_thresh`` (1): the distance at which a support point weighs 0.1.
        query_weight: the query's weight in its task (1/32). The reference puts the query in every
            batch of its 2,048-point sample and divides its weight (``query_point_weight``, 1) by
            the number of batches, ``ceil(2048 / points_per_task)`` = 32. At full weight the query
            outweighs its few near neighbours wherever the data are spread thin (the length of a
            maze), either label fits it, and ``p_NML`` is about 0.5 on visited goals too
            (``benchmarks/results/pointnmaze_teachers_cpu/README.md``).
        tasks_per_step: tasks averaged per meta step (``accumulation_steps``: 16).
        tasks_per_epoch: tasks of a training epoch (``train sample``: 512).
        chunk: queries evaluated at once by :meth:`nml_probability`.

    Examples:
        >>> import torch
        >>> _ = torch.manual_seed(0)
        >>> nml = MetaNMLClassifier(2, hidden_dim=256)  # narrower nets step too little to fit far points
        >>> _ = nml.fit(positives=torch.randn(100, 2) + 4.0, negatives=torch.randn(512, 2), epochs=3)
        >>> p = nml.nml_probability(torch.tensor([[0.0, 0.0], [4.0, 4.0], [-8.0, 8.0]]))
        >>> bool(p[0] < 0.3), bool(p[1] > 0.7), bool(0.3 < p[2] < 0.7)  # negative, positive, unvisited
        (True, True, True)
    """

    def __init__(
        self,
        in_dim: int,
        hidden_dim: int = 2048,
        layers: int = 2,
        *,
        inner_lr: float = 0.01,
        lr: float = 1e-3,
        points_per_task: int = 64,
        distance_scale: float = 1.0,
        query_weight: float = 1 / 32,
        tasks_per_step: int = 16,
        tasks_per_epoch: int = 512,
        chunk: int = 256,
    ) -> None:
        super().__init__()
        for name, value in (("hidden_dim", hidden_dim), ("layers", layers), ("inner_lr", inner_lr),
                            ("points_per_task", points_per_task), ("distance_scale", distance_scale),
                            ("query_weight", query_weight), ("tasks_per_step", tasks_per_step),
                            ("tasks_per_epoch", tasks_per_epoch), ("chunk", chunk)):
            if value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        self.in_dim, self.inner_lr, self.points_per_task = int(in_dim), float(inner_lr), int(points_per_task)
        self.distance_scale, self.query_weight = float(distance_scale), float(query_weight)
        self.tasks_per_step, self.tasks_per_epoch, self.chunk = int(tasks_per_step), int(tasks_per_epoch), int(chunk)
        sizes = [self.in_dim, *([hidden_dim] * layers), 1]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.register_buffer("train_points", torch.zeros(0, self.in_dim))
        self.register_buffer("train_labels", torch.zeros(0))
        self.register_buffer("fits", torch.zeros((), dtype=torch.long))
        self.optimizer = torch.optim.Adam(self.layers.parameters(), lr=lr)

    # ------------------------------------------------------------------ the network
    def forward(self, x: Tensor) -> Tensor:
        """``(*B,)`` logits of ``p(1 | x)`` (unadapted)."""
        return self._forward(x)[1][-1].squeeze(-1)

    def _forward(self, x: Tensor) -> tuple[list[Tensor], list[Tensor]]:
        """Each layer's input ``a_{l-1}`` and pre-activation ``z_l`` (the last ``z`` is the logit)."""
        inputs, pre = [], []
        for i, layer in enumerate(self.layers):
            inputs.append(x)
            z = layer(x)
            pre.append(z)
            x = torch.relu(z) if i < len(self.layers) - 1 else z
        return inputs, pre

    def _unit_errors(self, pre: list[Tensor]) -> list[Tensor]:
        """``delta_l``: the logit's gradient with respect to each layer's pre-activation."""
        delta = torch.ones_like(pre[-1])
        deltas = [delta]
        for layer, z in zip(reversed(self.layers[1:]), reversed(pre[:-1])):
            delta = (delta @ layer.weight) * (z > 0)
            deltas.append(delta)
        return deltas[::-1]

    def adapted_logits(self, tasks: NMLTasks, points: Tensor) -> Tensor:
        """Logits at ``points`` ``(n, m, d)`` of the network after one step on each of ``n`` tasks.

        Returns:
            ``(n, m)`` logits; exact for a one-step adaptation (module docstring).
        """
        s_in, s_pre = self._forward(tasks.support)  # (P, .)
        q_in, q_pre = self._forward(tasks.queries)  # (n, .)
        s_delta, q_delta = self._unit_errors(s_pre), self._unit_errors(q_pre)
        s_err = torch.sigmoid(s_pre[-1].squeeze(-1)) - tasks.support_labels  # (P,)
        q_err = torch.sigmoid(q_pre[-1].squeeze(-1)) - tasks.labels  # (n,)
        total = tasks.support_weights.sum(-1) + tasks.query_weight  # (n,)
        c_support = tasks.support_weights * s_err / total[:, None]  # (n, P)
        c_query = tasks.query_weight * q_err / total  # (n,)
        x = points
        for l, layer in enumerate(self.layers):
            # the step's change of W_l x + b_l: -lr sum_i c_i delta_{l,i} (a_{l-1,i} . x + 1)
            support_term = torch.einsum("np,nmp,pk->nmk", c_support, x @ s_in[l].T + 1, s_delta[l])
            query_term = (c_query[:, None] * ((x * q_in[l][:, None]).sum(-1) + 1))[..., None] * q_delta[l][:, None]
            z = layer(x) - self.inner_lr * (support_term + query_term)
            x = torch.relu(z) if l < len(self.layers) - 1 else z
        return x.squeeze(-1)

    # ------------------------------------------------------------------ tasks
    def tasks(self, queries: Tensor, labels: Tensor) -> NMLTasks:
        """Tasks on ``points_per_task`` support points drawn from the training set (shared by
        the batch), half of each label when both exist."""
        if not len(self.train_points):
            raise RuntimeError("MetaNMLClassifier has no training set: call fit first")
        support = self._draw_support()
        points, support_labels = self.train_points[support], self.train_labels[support]
        weights = torch.exp(-DISTANCE_RATE * torch.cdist(queries, points) / self.distance_scale)
        return NMLTasks(queries, labels.to(queries), points, support_labels, weights, self.query_weight)

    def _draw_support(self) -> Tensor:
        labels = self.train_labels
        by_label = [(labels == y).nonzero().flatten() for y in (0.0, 1.0)]
        by_label = [index for index in by_label if len(index)]
        share = math.ceil(self.points_per_task / len(by_label))
        picks = [index[torch.randint(len(index), (share,), device=index.device)] for index in by_label]
        return torch.cat(picks)[: self.points_per_task]

    # ------------------------------------------------------------------ training and scoring
    def meta_loss(self, tasks: NMLTasks) -> Tensor:
        """Mean over tasks of the adapted network's weighted loss on the task's own points."""
        n = len(tasks.queries)
        points = torch.cat([tasks.support.expand(n, -1, -1), tasks.queries[:, None]], 1)  # (n, P + 1, d)
        labels = torch.cat([tasks.support_labels.expand(n, -1), tasks.labels[:, None]], 1)
        weights = torch.cat([tasks.support_weights, torch.full((n, 1), tasks.query_weight).to(points)], 1)
        losses = F.binary_cross_entropy_with_logits(self.adapted_logits(tasks, points), labels, reduction="none")
        return ((weights * losses).sum(-1) / weights.sum(-1)).mean()

    def fit(self, positives: Tensor, negatives: Tensor, epochs: int = 1) -> float:
        """Sets the training set and meta-trains for ``epochs`` of ``tasks_per_epoch`` tasks, each a
        training point with a label drawn at random, ``tasks_per_step`` tasks per Adam step.

        Returns:
            the mean meta loss of the last epoch (``nan`` with ``epochs=0``).
        """
        points = torch.cat([negatives, positives]).to(self.train_labels.device, torch.float32)
        self.train_points = points
        self.train_labels = torch.cat([torch.zeros(len(negatives)), torch.ones(len(positives))]).to(points)
        losses = [math.nan]
        for _ in range(epochs):
            queries = points[torch.randint(len(points), (self.tasks_per_epoch,), device=points.device)]
            labels = torch.randint(2, (self.tasks_per_epoch,), device=points.device).to(points)
            losses = []
            for batch in torch.arange(self.tasks_per_epoch).split(self.tasks_per_step):
                loss = self.meta_loss(self.tasks(queries[batch], labels[batch]))
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                losses.append(float(loss.detach()))
        self.fits += 1
        return sum(losses) / len(losses)

    @torch.no_grad()
    def nml_probability(self, queries: Tensor) -> Tensor:
        """``(n,)`` ``p_NML(1 | q)`` of each query (module docstring)."""
        out = []
        for chunk in queries.to(self.train_points).split(self.chunk):
            n = len(chunk)
            both = chunk.repeat(2, 1)
            labels = torch.cat([torch.zeros(n), torch.ones(n)]).to(chunk)
            logits = self.adapted_logits(self.tasks(both, labels), both[:, None]).squeeze(-1)
            p0, p1 = torch.sigmoid(-logits[:n]), torch.sigmoid(logits[n:])
            out.append(p1 / (p0 + p1))
        return torch.cat(out) if out else queries.new_zeros(0)

    # ------------------------------------------------------------------ checkpointing
    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        for name in ("train_points", "train_labels"):  # the training set's size varies
            if prefix + name in state_dict:
                setattr(self, name, torch.empty_like(state_dict[prefix + name]))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def get_extra_state(self) -> dict:
        return {"optimizer": self.optimizer.state_dict()}

    def set_extra_state(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
