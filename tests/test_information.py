import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from learner.information import hierarchical_kl, mutual_information, option_posterior


def _log_dist(g, *shape):
    return torch.log_softmax(torch.randn(*shape, generator=g, dtype=torch.float64) * 3, dim=-1)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 6), st.integers(2, 6), st.integers(1, 8))
def test_hierarchical_kl_bound_holds(seed, k, a, n):
    g = torch.Generator().manual_seed(seed)
    lhs, rhs = hierarchical_kl(_log_dist(g, n, k), _log_dist(g, n, k), _log_dist(g, n, k, a), _log_dist(g, n, k, a))
    assert (lhs >= -1e-12).all()
    assert (lhs <= rhs + 1e-9).all()


def test_hierarchical_kl_is_tight_with_one_option():
    g = torch.Generator().manual_seed(0)
    zero = torch.zeros(5, 1, dtype=torch.float64)
    lhs, rhs = hierarchical_kl(zero, zero, _log_dist(g, 5, 1, 4), _log_dist(g, 5, 1, 4))
    assert torch.allclose(lhs, rhs)


def _identical_options(g, n, k):
    same = _log_dist(g, n, 1, 4).expand(n, k, 4)
    actions = torch.randint(0, 4, (n,), generator=g)
    return same.gather(2, actions.view(-1, 1, 1).expand(-1, k, 1)).squeeze(2)


def test_mi_is_zero_when_all_options_are_identical():
    g = torch.Generator().manual_seed(1)
    n, k = 64, 4
    gate = _log_dist(g, 1, k).expand(n, k)  # the same gate everywhere
    info = mutual_information(gate, _identical_options(g, n, k))
    assert abs(info.mi.item()) < 1e-12


def test_with_identical_options_mi_is_what_the_gate_alone_says_about_the_state():
    # the actions then carry no information on o, so Î = I(O; S) of the gate
    g = torch.Generator().manual_seed(1)
    n, k = 64, 4
    gate = _log_dist(g, n, k)
    info = mutual_information(gate, _identical_options(g, n, k))
    p = gate.exp()
    p_hat = p.mean(0)
    i_os = -(p_hat * p_hat.log()).sum() + (p * gate).sum(1).mean()
    assert info.mi.item() == pytest.approx(i_os.item(), abs=1e-9)


@pytest.mark.parametrize("k", [2, 3, 4])
def test_mi_is_log_k_for_a_uniform_gate_over_disjoint_options(k):
    n = 40 * k
    gate = torch.full((n, k), -math.log(k), dtype=torch.float64)
    actions = torch.arange(n) % k
    # option o plays action o (almost surely): disjoint supports
    eps = 1e-12
    probs = torch.full((k, k), eps, dtype=torch.float64) + torch.eye(k, dtype=torch.float64)
    logp = torch.log(probs / probs.sum(1, keepdim=True))
    taken = logp[:, actions].T  # (n, k): log π(a_t | o)
    info = mutual_information(gate, taken)
    assert info.mi.item() == pytest.approx(math.log(k), abs=1e-6)
    assert info.h_o.item() == pytest.approx(math.log(k), abs=1e-9)
    assert info.h_o_given_x.item() == pytest.approx(0, abs=1e-6)


def test_mi_is_differentiable_and_bounded():
    g = torch.Generator().manual_seed(2)
    gate = torch.randn(32, 4, generator=g, dtype=torch.float64, requires_grad=True)
    opt = torch.randn(32, 4, generator=g, dtype=torch.float64, requires_grad=True)
    info = mutual_information(torch.log_softmax(gate, -1), torch.log_softmax(opt, -1))
    assert 0 <= info.mi.item() <= math.log(4) + 1e-9
    info.mi.backward()
    assert gate.grad.abs().sum() > 0 and opt.grad.abs().sum() > 0
    post = option_posterior(torch.log_softmax(gate, -1), torch.log_softmax(opt, -1)).exp()
    assert torch.allclose(post.sum(1), torch.ones(32, dtype=torch.float64))


def test_usage_shortfall_is_the_kl_of_uniform_from_the_gates_mean_choice():
    from learner.information import usage_shortfall

    gen = torch.Generator().manual_seed(0)
    gate = torch.log_softmax(3 * torch.randn(50, 4, generator=gen), dim=1)
    p_bar = gate.exp().mean(0)
    expected = (0.25 * torch.log(0.25 / p_bar)).sum()
    assert torch.allclose(usage_shortfall(gate), expected, atol=1e-6)
    # deterministic per state, but every option picked equally often: no shortfall
    even = torch.log(torch.eye(4).repeat(3, 1).clamp_min(1e-30))
    assert abs(usage_shortfall(even).item()) < 1e-6


def test_usage_shortfall_pulls_hardest_towards_the_rarest_option():
    from learner.information import usage_shortfall

    logits = torch.tensor([[-3.0, 1.0, 0.5, 0.0]] * 8, requires_grad=True)  # option 0 is dying
    usage_shortfall(torch.log_softmax(logits, dim=1)).backward()
    ascent = -logits.grad[0]  # the direction that lowers the shortfall
    assert ascent.argmax().item() == 0 and ascent[0] > 0 > ascent[1]
    # Ĥ(O), the part of Î that asks for even usage, pulls the dying option up far less
    logits2 = logits.detach().clone().requires_grad_(True)
    p = torch.softmax(logits2, dim=1).mean(0)
    (-(p * p.log()).sum()).backward()
    assert ascent[0] > 3 * logits2.grad[0, 0]


def test_usage_shortfall_over_some_options_ignores_the_others_share():
    from learner.information import usage_shortfall

    # two task options picked evenly and rarely beside a popular eigenoption: even among themselves
    gate = torch.log(torch.tensor([[0.1, 0.1, 0.8], [0.2, 0.2, 0.6]]))
    assert abs(usage_shortfall(gate[:, :2], renormalise=True).item()) < 1e-6
    assert usage_shortfall(gate[:, :2]).item() > 1.0  # unnormalised, it would pull them up
    uneven = torch.log(torch.tensor([[0.3, 0.1, 0.6]]))
    expected = -(0.5 * math.log(0.75) + 0.5 * math.log(0.25) + math.log(2))
    assert usage_shortfall(uneven[:, :2], renormalise=True).item() == pytest.approx(expected, abs=1e-6)
