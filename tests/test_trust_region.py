import pytest
import torch
from torch import nn

from learner.information import categorical_kl
from learner.trust_region import (
    ParamSlice, TrustRegionConfig, assign, categorical_fvp, fisher_vector_product, flat, flat_grad, slices_of,
    trust_region_step,
)
from nets.linalg import conjugate_gradient


@pytest.mark.parametrize("n, seed", [(5, 0), (20, 1), (50, 2)])
def test_cg_solves_spd_systems(n, seed):
    g = torch.Generator().manual_seed(seed)
    m = torch.randn(n, n, generator=g, dtype=torch.float64)
    a = m @ m.T + n * torch.eye(n, dtype=torch.float64)
    b = torch.randn(n, generator=g, dtype=torch.float64)
    x = conjugate_gradient(lambda v: a @ v, b, iters=n, tol=1e-20)
    assert torch.allclose(a @ x, b, atol=1e-8)
    assert torch.allclose(x, torch.linalg.solve(a, b), atol=1e-8)


def test_preconditioned_cg_solves_ill_conditioned_systems_in_fewer_iterations():
    g = torch.Generator().manual_seed(3)
    n = 60
    diag = torch.logspace(-3, 3, n, dtype=torch.float64)
    low = torch.randn(n, 3, generator=g, dtype=torch.float64)
    a = torch.diag(diag) + low @ low.T  # a wide diagonal plus a low-rank part, as in the spectral step
    b = torch.randn(n, generator=g, dtype=torch.float64)
    exact = torch.linalg.solve(a, b)
    plain = conjugate_gradient(lambda v: a @ v, b, iters=8, tol=1e-30)
    pre = conjugate_gradient(lambda v: a @ v, b, iters=8, tol=1e-30, precondition=lambda r: r / diag)
    assert torch.allclose(pre, exact, rtol=1e-6, atol=1e-9)
    assert (plain - exact).norm() > 1e3 * (pre - exact).norm()


def _tiny_policy(seed=0):
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 3)).double()
    x = torch.randn(16, 3, dtype=torch.float64)
    return net, x


def test_fisher_vector_product_equals_the_explicit_hessian_of_the_kl():
    net, x = _tiny_policy()
    slices = slices_of(net.parameters())
    with torch.no_grad():
        old = torch.log_softmax(net(x), -1)
    theta0 = flat(slices).detach().clone()

    def kl_at(theta):
        i, params = 0, {}
        for name, p in net.named_parameters():
            params[name] = theta[i:i + p.numel()].view_as(p)
            i += p.numel()
        out = torch.func.functional_call(net, params, (x,))
        return categorical_kl(old, torch.log_softmax(out, -1)).mean()

    hessian = torch.autograd.functional.hessian(kl_at, theta0)
    v = torch.randn(theta0.numel(), dtype=torch.float64)
    fvp = fisher_vector_product(lambda: categorical_kl(old, torch.log_softmax(net(x), -1)).mean(), slices, 0.0)
    assert torch.allclose(fvp(v), hessian @ v, atol=1e-10)
    damped = fisher_vector_product(lambda: categorical_kl(old, torch.log_softmax(net(x), -1)).mean(), slices, 0.1)
    assert torch.allclose(damped(v), hessian @ v + 0.1 * v, atol=1e-10)


def test_categorical_fvp_equals_the_explicit_hessian_of_the_weighted_kl():
    net, x = _tiny_policy(3)
    slices = slices_of(net.parameters())
    with torch.no_grad():
        old = torch.log_softmax(net(x), -1)
    weight = torch.rand(len(x), generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    theta0 = flat(slices).detach().clone()

    def kl_at(theta, w):
        i, params = 0, {}
        for name, p in net.named_parameters():
            params[name] = theta[i:i + p.numel()].view_as(p)
            i += p.numel()
        out = torch.func.functional_call(net, params, (x,))
        return (w * categorical_kl(old, torch.log_softmax(out, -1))).mean()

    v = torch.randn(theta0.numel(), dtype=torch.float64)
    for w, damping in ((None, 0.0), (weight, 0.1)):
        hessian = torch.autograd.functional.hessian(lambda t, w=w: kl_at(t, 1.0 if w is None else w), theta0)
        fvp = categorical_fvp(lambda w=w: (torch.log_softmax(net(x), -1), w), slices, damping)
        assert torch.allclose(fvp(v), hessian @ v + damping * v, atol=1e-10)
        assert torch.allclose(fvp(2 * v), 2 * fvp(v), atol=1e-10)  # the graph is reused, and stays linear


def _problem(seed):
    net, x = _tiny_policy(seed)
    g = torch.Generator().manual_seed(seed)
    adv = torch.randn(16, generator=g, dtype=torch.float64)
    actions = torch.randint(0, 3, (16,), generator=g)
    with torch.no_grad():
        old = torch.log_softmax(net(x), -1)

    def surrogate():
        lp = torch.log_softmax(net(x), -1)
        ratio = torch.exp(lp.gather(1, actions[:, None]).squeeze(1) - old.gather(1, actions[:, None]).squeeze(1))
        return (ratio * adv).mean()

    def kl():
        return categorical_kl(old, torch.log_softmax(net(x), -1)).mean()
    return net, surrogate, kl


@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("max_kl", [1e-4, 1e-2, 0.5])
def test_line_search_never_accepts_a_worse_or_too_far_step(seed, max_kl):
    net, surrogate, kl = _problem(seed)
    slices = slices_of(net.parameters())
    before = flat(slices).detach().clone()
    with torch.no_grad():
        s0 = surrogate().item()
    r = trust_region_step(slices, surrogate, kl, TrustRegionConfig(max_kl=max_kl, max_backtracks=10))
    with torch.no_grad():
        s1, k1 = surrogate().item(), kl().item()
    if r.accepted:
        assert s1 > s0 and k1 <= max_kl
        assert r.kl == pytest.approx(k1) and r.surrogate_gain == pytest.approx(s1 - s0)
    else:
        assert torch.equal(flat(slices), before)


def test_line_search_reverts_when_no_step_can_improve():
    net, _, kl = _problem(0)
    slices = slices_of(net.parameters())
    before = flat(slices).detach().clone()
    calls = {"n": 0}

    def adversarial():  # its gradient points up, but every evaluated step looks worse
        calls["n"] += 1
        value = net[0].weight.sum()
        return value if calls["n"] == 1 else value - 1e6
    r = trust_region_step(slices, adversarial, kl, TrustRegionConfig(max_kl=0.01, max_backtracks=5))
    assert not r.accepted and r.backtracks == 5
    assert torch.equal(flat(slices), before)


def test_param_slices_touch_only_their_member():
    w = nn.Parameter(torch.zeros(3, 2, 2))
    b = nn.Parameter(torch.zeros(6, 1))
    slices = [ParamSlice(w, 1), ParamSlice(b, slice(2, 4))]
    assert flat(slices).numel() == 4 + 2
    assign(slices, torch.arange(6.0))
    assert w[0].abs().sum() == 0 and w[2].abs().sum() == 0 and w[1].flatten().tolist() == [0, 1, 2, 3]
    assert b.flatten().tolist() == [0, 0, 4, 5, 0, 0]


def test_flat_grad_of_a_tensor_is_torch_s_vector_jacobian_product_bit_for_bit():
    torch.manual_seed(3)
    net = torch.nn.Sequential(torch.nn.Linear(5, 8), torch.nn.Tanh(), torch.nn.Linear(8, 3))
    out = torch.log_softmax(net(torch.randn(40, 5)), -1)
    w = torch.randn(40, 3)
    want = torch.cat([g.reshape(-1) for g in torch.autograd.grad(out, list(net.parameters()), grad_outputs=w,
                                                                 retain_graph=True)])
    assert torch.equal(flat_grad(out, slices_of(net.parameters()), grad_outputs=w), want)
