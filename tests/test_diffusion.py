"""Tests of the goal diffusion model (paper Eq. 5-10, 19-20)."""
from __future__ import annotations

import math

import pytest
import torch

from torchrl_dicurl.modules import (
    GoalDenoiser,
    GoalDiffusion,
    linear_beta_schedule,
    SinusoidalTimeEmbedding,
    vp_beta_schedule,
)

GOAL_DIM, STATE_DIM = 2, 4


def make_diffusion(n_steps: int = 10, hidden_dim: int = 32, **kwargs) -> GoalDiffusion:
    torch.manual_seed(0)
    denoiser = GoalDenoiser(GOAL_DIM, STATE_DIM, hidden_dim=hidden_dim)
    return GoalDiffusion(denoiser, n_steps=n_steps, **kwargs)


# ---------------------------------------------------------------- schedules
def test_vp_schedule_values():
    betas = vp_beta_schedule(10)
    assert betas.shape == (10,)
    assert betas[0].item() == pytest.approx(0.0578, abs=1e-3)
    assert betas[-1].item() == pytest.approx(0.6135, abs=1e-3)
    assert (betas[1:] > betas[:-1]).all()
    for n_steps in (10, 50):
        expected = [
            1 - math.exp(-0.1 / n_steps - 0.5 * 9.9 * (2 * k - 1) / n_steps**2)
            for k in range(1, n_steps + 1)
        ]
        torch.testing.assert_close(vp_beta_schedule(n_steps), torch.tensor(expected))


def test_linear_schedule_values():
    betas = linear_beta_schedule(5)
    torch.testing.assert_close(betas, torch.tensor([1e-4, 5.075e-3, 1.005e-2, 1.5025e-2, 2e-2]))
    with pytest.raises(ValueError):
        vp_beta_schedule(0)
    torch.testing.assert_close(linear_beta_schedule(3, 0.1, 0.1), torch.full((3,), 0.1))  # constant is fine


@pytest.mark.parametrize("start, end", [(0.5, 0.1), (0.0, 0.1), (0.1, 1.0), (0.1, 1.5)])
def test_linear_schedule_needs_betas_in_the_open_unit_interval(start, end):
    with pytest.raises(ValueError, match="need 0 < beta_start <= beta_end < 1"):
        linear_beta_schedule(5, beta_start=start, beta_end=end)


@pytest.mark.parametrize("schedule", ["vp", "linear"])
def test_buffers_follow_the_schedule(schedule):
    diffusion = make_diffusion(schedule=schedule)
    betas = vp_beta_schedule(10) if schedule == "vp" else linear_beta_schedule(10)
    torch.testing.assert_close(diffusion.betas, betas)
    torch.testing.assert_close(diffusion.alphas_cumprod, torch.cumprod(1 - betas, 0))
    torch.testing.assert_close(diffusion.sqrt_alphas_cumprod ** 2, diffusion.alphas_cumprod)
    torch.testing.assert_close(
        diffusion.sqrt_one_minus_alphas_cumprod**2, 1 - diffusion.alphas_cumprod
    )
    # at k = 1 the posterior mean is g_0 itself
    assert diffusion.posterior_mean_coef1[0].item() == pytest.approx(1.0)
    assert diffusion.posterior_mean_coef2[0].item() == pytest.approx(0.0, abs=1e-7)
    assert "alphas_cumprod" in diffusion.state_dict()


def test_time_embedding():
    emb = SinusoidalTimeEmbedding(16)
    out = emb(torch.tensor([[1, 2], [3, 10]]))
    assert out.shape == (2, 2, 16)
    assert not torch.allclose(out[0, 0], out[1, 1])


# ------------------------------------------------------------ forward process
def test_q_sample_matches_iterated_forward_process():
    diffusion = make_diffusion()
    n = 40_000
    g0 = torch.tensor([1.5, -0.5]).expand(n, GOAL_DIM)
    torch.manual_seed(1)
    for k in (1, 4, 10):
        closed = diffusion.q_sample(g0, torch.full((n,), k))
        iterated = g0.clone()
        for beta in diffusion.betas[:k]:  # Eq. 5, step by step
            iterated = (1 - beta).sqrt() * iterated + beta.sqrt() * torch.randn_like(iterated)
        alpha_bar = diffusion.alphas_cumprod[k - 1]
        for samples in (closed, iterated):
            torch.testing.assert_close(
                samples.mean(0), alpha_bar.sqrt() * g0[0], atol=0.02, rtol=0
            )
            torch.testing.assert_close(
                samples.var(0), (1 - alpha_bar).expand(GOAL_DIM), atol=0.0, rtol=0.05
            )
        torch.testing.assert_close(closed.mean(0), iterated.mean(0), atol=0.03, rtol=0)


@pytest.mark.parametrize("batch", [(16,), (4, 16)])  # one goal per state; a set of goals per trajectory
def test_predict_start_inverts_q_sample(batch):
    diffusion = make_diffusion()
    g0, noise = torch.randn(*batch, GOAL_DIM), torch.randn(*batch, GOAL_DIM)
    k = torch.randint(1, 11, batch)
    g_k = diffusion.q_sample(g0, k, noise)
    torch.testing.assert_close(diffusion.predict_start_from_noise(g_k, k, noise), g0)


# ------------------------------------------------------------ reverse process
def test_p_mean_equals_eq8_without_clipping():
    diffusion = make_diffusion(clip_denoised=False, goal_low=-0.1, goal_high=0.1)
    g_k, state = 2 * torch.randn(64, GOAL_DIM), torch.randn(64, STATE_DIM)
    k = torch.randint(1, 11, (64,))
    eps = diffusion.denoiser(g_k, state, k)
    beta, alpha = diffusion.betas[k - 1, None], diffusion.alphas[k - 1, None]
    alpha_bar = diffusion.alphas_cumprod[k - 1, None]
    eq8 = (g_k - beta / (1 - alpha_bar).sqrt() * eps) / alpha.sqrt()
    torch.testing.assert_close(diffusion.p_mean(g_k, state, k), eq8, atol=1e-5, rtol=1e-5)
    # with clipping on, tight bounds change the mean
    diffusion.clip_denoised = True
    assert not torch.allclose(diffusion.p_mean(g_k, state, k), eq8, atol=1e-3)


def test_last_step_adds_no_noise():
    diffusion = make_diffusion()
    g_k, state = torch.randn(8, GOAL_DIM), torch.randn(8, STATE_DIM)
    noise_a, noise_b = torch.randn(8, GOAL_DIM), torch.randn(8, GOAL_DIM)
    ones = torch.ones(8, dtype=torch.long)
    step_a = diffusion.p_sample(g_k, state, ones, noise=noise_a)
    step_b = diffusion.p_sample(g_k, state, ones, noise=noise_b)
    torch.testing.assert_close(step_a, step_b)
    torch.testing.assert_close(step_a, diffusion.p_mean(g_k, state, ones))
    # at k = 2 the noise enters with sigma = sqrt(beta_2) (Eq. 9)
    twos = 2 * ones
    diff = diffusion.p_sample(g_k, state, twos, noise_a) - diffusion.p_sample(
        g_k, state, twos, noise_b
    )
    torch.testing.assert_close(diff, diffusion.betas[1].sqrt() * (noise_a - noise_b))


@pytest.mark.parametrize("variance", ["beta", "posterior"])
def test_reverse_step_noise_has_the_chosen_variance(variance):
    diffusion = make_diffusion(reverse_variance=variance)
    g_k, state = torch.randn(8, GOAL_DIM), torch.randn(8, STATE_DIM)
    noise_a, noise_b = torch.randn(8, GOAL_DIM), torch.randn(8, GOAL_DIM)
    k = torch.full((8,), 5, dtype=torch.long)
    diff = diffusion.p_sample(g_k, state, k, noise_a) - diffusion.p_sample(g_k, state, k, noise_b)
    expected = diffusion.betas[4] if variance == "beta" else diffusion.posterior_variance[4]
    torch.testing.assert_close(diff, expected.float().sqrt() * (noise_a - noise_b))
    assert diffusion.posterior_variance[4] < diffusion.betas[4]  # the two choices differ
    with pytest.raises(ValueError, match="reverse_variance"):
        make_diffusion(reverse_variance="ddim")


def test_sample_shapes_and_chain_order():
    diffusion = make_diffusion()
    state = torch.randn(3, 5, STATE_DIM)
    goal, chain = diffusion.sample(
        state, return_chain=True, generator=torch.Generator().manual_seed(7)
    )
    assert goal.shape == (3, 5, GOAL_DIM)
    assert chain.shape == (11, 3, 5, GOAL_DIM)
    torch.testing.assert_close(chain[-1], goal)
    # chain[0] is g_N, the first draw of the generator
    first_draw = torch.randn((3, 5, GOAL_DIM), generator=torch.Generator().manual_seed(7))
    torch.testing.assert_close(chain[0], first_draw)
    # the last step maps g_1 to g_0 without noise
    with torch.no_grad():
        torch.testing.assert_close(chain[-1], diffusion.p_mean(chain[-2], state, 1))
    # same generator seed, same sample
    again = diffusion.sample(state, generator=torch.Generator().manual_seed(7))
    torch.testing.assert_close(again, goal)


def test_keep_graph():
    diffusion = make_diffusion()
    state = torch.randn(4, STATE_DIM)
    assert not diffusion.sample(state).requires_grad
    goal = diffusion.sample(state, keep_graph=True)
    assert goal.requires_grad
    goal.sum().backward()
    first_layer = diffusion.denoiser.net[0]
    assert first_layer.weight.grad is not None and first_layer.weight.grad.abs().sum() > 0


def test_clamping_respects_bounds():
    low, high = torch.tensor([-0.2, 0.0]), torch.tensor([0.1, 0.3])
    clipped = make_diffusion(goal_low=low, goal_high=high)
    goals = clipped.sample(torch.randn(512, STATE_DIM))
    assert (goals >= low).all() and (goals <= high).all()
    unclipped = make_diffusion(goal_low=low, goal_high=high, clip_denoised=False)
    goals = unclipped.sample(torch.randn(512, STATE_DIM))
    assert ((goals < low) | (goals > high)).any()


def test_invalid_arguments():
    diffusion = make_diffusion()
    g, s = torch.randn(4, GOAL_DIM), torch.randn(4, STATE_DIM)
    for bad_k in (0, 11):
        with pytest.raises(ValueError, match="1..10"):
            diffusion.p_sample(g, s, torch.full((4,), bad_k))
    with pytest.raises(ValueError, match=r"\(4, 3\)"):
        diffusion.p_losses(torch.randn(4, 3), s)
    with pytest.raises(ValueError, match="state"):
        diffusion.sample(torch.randn(4, STATE_DIM + 1))
    with pytest.raises(ValueError, match="both"):
        make_diffusion(goal_low=0.0)
    with pytest.raises(ValueError, match="schedule"):
        make_diffusion(schedule="cosine")


def test_p_losses_is_eq10():
    diffusion = make_diffusion()
    g0, s = torch.randn(16, GOAL_DIM), torch.randn(16, STATE_DIM)
    k, noise = torch.randint(1, 11, (16,)), torch.randn(16, GOAL_DIM)
    alpha_bar = diffusion.alphas_cumprod[k - 1, None]
    g_k = alpha_bar.sqrt() * g0 + (1 - alpha_bar).sqrt() * noise
    expected = (noise - diffusion.denoiser(g_k, s, k)).pow(2).mean()
    torch.testing.assert_close(diffusion.p_losses(g0, s, k=k, noise=noise), expected)
    assert diffusion.p_losses(g0, s).shape == ()


def test_p_losses_draws_one_step_per_goal_uniformly_from_1_to_n():
    """Eq. 10's k ~ U{1..N}: one draw per batch element, every step, no other."""
    diffusion = make_diffusion()
    seen = []
    diffusion.denoiser.register_forward_hook(lambda module, args, output: seen.append(args[2]))
    n = 20_000
    diffusion.p_losses(torch.randn(n, GOAL_DIM), torch.randn(n, STATE_DIM))
    (k,) = seen
    assert k.shape == (n,)
    counts = torch.bincount(k, minlength=12)
    assert counts[0] == 0 and counts[11:].sum() == 0 and (counts[1:11] > 0).all()
    # each of the 10 steps near n / 10 (binomial sd 42): 5 sd
    assert ((counts[1:11] - n / 10).abs() < 210).all(), counts


def test_the_reverse_chain_adds_sigma_k_noise_at_every_step_but_the_last():
    """chain[i + 1] - mu_theta(chain[i], s, k) is N(0, sigma_k^2) for k = N..2, and 0 at k = 1."""
    diffusion = make_diffusion()
    state = torch.randn(4000, STATE_DIM)
    _, chain = diffusion.sample(state, return_chain=True, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        for i, k in enumerate(range(10, 0, -1)):
            residual = chain[i + 1] - diffusion.p_mean(chain[i], state, k)
            if k == 1:
                torch.testing.assert_close(residual, torch.zeros_like(residual))
            else:
                sigma = diffusion.betas[k - 1].sqrt()
                assert residual.std().item() == pytest.approx(sigma.item(), rel=0.05), k


# ------------------------------------------------------------------ learning
def ring_goals(state: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """g = s[:2] + a point on the unit circle at a uniform angle."""
    angle = 2 * math.pi * torch.rand(state.shape[:-1], generator=generator)
    return state[..., :2] + torch.stack([angle.cos(), angle.sin()], -1)


def sliced_wasserstein(a: torch.Tensor, b: torch.Tensor, generator: torch.Generator) -> float:
    directions = torch.randn(a.shape[-1], 64, generator=generator)
    directions = directions / directions.norm(dim=0)
    proj_a, proj_b = (a @ directions).sort(0).values, (b @ directions).sort(0).values
    return (proj_a - proj_b).abs().mean().item()


def held_out_metrics(diffusion: GoalDiffusion) -> tuple[float, float]:
    """Mean sliced W1 to the true conditional ring and mean radius, over 8 held-out states."""
    gen = torch.Generator().manual_seed(123)
    distances, radii = [], []
    for _ in range(8):
        state = (4 * torch.rand(1, STATE_DIM, generator=gen) - 2).expand(256, STATE_DIM)
        generated = diffusion.sample(state, generator=gen) - state[:, :2]
        true = ring_goals(state, gen) - state[:, :2]
        distances.append(sliced_wasserstein(generated, true, gen))
        radii.append(generated.norm(dim=-1).mean().item())
    return sum(distances) / len(distances), sum(radii) / len(radii)


def test_learns_a_state_conditional_ring():
    diffusion = make_diffusion(hidden_dim=128)
    untrained_w, _ = held_out_metrics(diffusion)
    optimizer = torch.optim.Adam(diffusion.parameters(), lr=2e-3)
    torch.manual_seed(0)
    for _ in range(1500):
        state = 4 * torch.rand(256, STATE_DIM) - 2
        loss = diffusion.p_losses(ring_goals(state), state)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    trained_w, radius = held_out_metrics(diffusion)
    # measured: untrained about 11, trained about 0.09, radius about 0.90. For scale: a model
    # that puts every goal at the ring's centre scores 2 / pi = 0.64.
    assert trained_w < 0.4 * untrained_w
    assert trained_w < 0.2, f"sliced W1 {trained_w:.3f} (untrained {untrained_w:.3f})"
    assert abs(radius - 1.0) < 0.15, f"mean radius {radius:.3f}"
