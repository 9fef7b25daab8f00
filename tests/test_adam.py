"""nets/adam.py takes the same steps as torch.optim.Adam, and their checkpoints load into each other."""

import pytest
import torch

from nets.adam import Adam


def _pair(seed=0):
    torch.manual_seed(seed)
    a = torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.Tanh(), torch.nn.Linear(7, 3))
    b = torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.Tanh(), torch.nn.Linear(7, 3))
    b.load_state_dict(a.state_dict())
    return a, b


def _steps(net, opt, n, seed=1, skip_last=False):
    g = torch.Generator().manual_seed(seed)
    for i in range(n):
        x, y = torch.randn(16, 5, generator=g), torch.randn(16, 3, generator=g)
        opt.zero_grad()
        loss = ((net(x) - y) ** 2).mean()
        if skip_last and i % 2:  # the last layer gets no gradient on odd steps: it must not move then
            loss = (net[0](x) ** 2).mean()
        loss.backward()
        opt.step()


@pytest.mark.parametrize("skip_last", [False, True])
def test_the_same_steps_as_torch_adam_bit_for_bit(skip_last):
    ours, theirs = _pair()
    _steps(ours, Adam(ours.parameters(), lr=3e-3), 25, skip_last=skip_last)
    _steps(theirs, torch.optim.Adam(theirs.parameters(), lr=3e-3), 25, skip_last=skip_last)
    for (name, p), q in zip(ours.named_parameters(), theirs.parameters()):
        assert torch.equal(p, q), name
    assert not torch.equal(ours[0].weight, _pair()[0][0].weight)  # it moved


def test_state_dicts_load_both_ways_and_go_on_the_same():
    ours, theirs = _pair()
    opt_ours, opt_theirs = Adam(ours.parameters(), lr=1e-2), torch.optim.Adam(theirs.parameters(), lr=1e-2)
    _steps(ours, opt_ours, 5)
    _steps(theirs, opt_theirs, 5)
    # swap the optimisers' states, then go on: still the same weights
    swapped_ours, swapped_theirs = Adam(ours.parameters()), torch.optim.Adam(theirs.parameters())
    swapped_ours.load_state_dict(opt_theirs.state_dict())
    swapped_theirs.load_state_dict(opt_ours.state_dict())
    assert swapped_ours.lr == 1e-2
    _steps(ours, swapped_ours, 5, seed=2)
    _steps(theirs, swapped_theirs, 5, seed=2)
    for p, q in zip(ours.parameters(), theirs.parameters()):
        assert torch.equal(p, q)


def test_a_state_of_other_parameters_is_refused():
    ours, _ = _pair()
    other = torch.nn.Linear(2, 2)
    opt = torch.optim.Adam(other.parameters())
    _steps(torch.nn.Sequential(other), opt, 0)
    with pytest.raises(ValueError, match="parameters"):
        Adam(ours.parameters()).load_state_dict(opt.state_dict())
    with pytest.raises(ValueError, match="empty"):
        Adam([])
