"""GAE (learn/rollout.gae) against its definition, written out term by term: over a sweep of
gamma and lambda, lambda = 1 as discounted Monte-Carlo returns, lambda = 0 as one-step TD, and
an end at the time limit cutting the bootstrap as habitat does."""

import itertools

import pytest
import torch

from pirlnav.learn.rollout import gae


def by_definition(r, v, done, nv, g, lam):
    """A_t = sum_l (g lam)^l delta_{t+l} up to the end of t's episode (or of the rollout),
    delta_t = r_t + g V(s_{t+1}) (0 after an end) - V(s_t): a double loop, no recursion."""
    t_len, n = r.shape
    adv = torch.zeros(t_len, n, dtype=torch.float64)
    for e, t in itertools.product(range(n), range(t_len)):
        total = 0.0
        for k in range(t, t_len):
            v_next = 0.0 if done[k, e] else float(nv[e] if k == t_len - 1 else v[k + 1, e])
            delta = float(r[k, e]) + g * v_next - float(v[k, e])
            total += (g * lam) ** (k - t) * delta
            if done[k, e]:
                break
        adv[t, e] = total
    return adv


@pytest.fixture
def rollout():
    gen = torch.Generator().manual_seed(0)
    t_len, n = 9, 4
    r = torch.randn(t_len, n, generator=gen, dtype=torch.float64)
    v = torch.randn(t_len, n, generator=gen, dtype=torch.float64)
    done = torch.rand(t_len, n, generator=gen) < 0.25
    done[:, 0] = False  # one env without an end: the bootstrap reaches back to step 0
    nv = torch.randn(n, generator=gen, dtype=torch.float64)
    return r, v, done, nv


@pytest.mark.parametrize(
    "g,lam", list(itertools.product((0.0, 0.5, 0.9, 0.99), (0.0, 0.5, 0.95, 1.0)))
)
def test_gae_is_its_definition(rollout, g, lam):
    r, v, done, nv = rollout
    adv, ret = gae(r, v, done, nv, g, lam)
    assert torch.allclose(adv, by_definition(r, v, done, nv, g, lam), atol=1e-10)
    assert torch.allclose(ret, adv + v)


def test_lambda_1_gives_discounted_monte_carlo_returns(rollout):
    r, v, done, nv = rollout
    g = 0.9
    _, ret = gae(r, v, done, nv, g, 1.0)
    t_len, n = r.shape
    for e, t in itertools.product(range(n), range(t_len)):
        want, disc = 0.0, 1.0
        for k in range(t, t_len):
            want += disc * float(r[k, e])
            disc *= g
            if done[k, e]:
                break
        else:
            want += disc * float(nv[e])  # no end before the rollout's: bootstrap
        assert float(ret[t, e]) == pytest.approx(want, abs=1e-10), (t, e)


def test_lambda_0_gives_one_step_td(rollout):
    r, v, done, nv = rollout
    g = 0.99
    adv, _ = gae(r, v, done, nv, g, 0.0)
    v_next = torch.cat([v[1:], nv[None]]) * (~done).to(v.dtype)
    assert torch.allclose(adv, r + g * v_next - v, atol=1e-12)


def test_an_end_at_the_time_limit_is_terminal():
    """habitat (and PIRLNav) treat a time-limit end as terminal: no bootstrap from the state
    after it, however high its value, and the trace is cut there."""
    r = torch.tensor([[0.0], [0.0]], dtype=torch.float64)
    v = torch.tensor([[1.0], [1.0]], dtype=torch.float64)
    truncated = torch.tensor([[False], [True]])  # step 1 hit max_episode_steps
    adv, ret = gae(r, v, truncated, torch.tensor([100.0], dtype=torch.float64), 0.9, 0.95)
    assert float(ret[1, 0]) == 0.0 and float(adv[1, 0]) == -1.0
    assert float(ret[0, 0]) == pytest.approx(0.9 * 1.0 + 0.9 * 0.95 * -1.0 + 0.0)
