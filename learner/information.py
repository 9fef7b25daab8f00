"""The mutual-information regulariser and the hierarchical KL bound.

X = (s, a). The posterior over options is
p(o | s, a) = π(a | s, o) π_g(o | s) / Σ_o' π(a | s, o') π_g(o' | s),
p̂(o) its batch mean, Ĥ(O) = −Σ p̂ log p̂, Ĥ(O | X) = −mean_t Σ_o p log p,
and Î = Ĥ(O) − Ĥ(O | X) ∈ [0, log k].
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch


class Information(NamedTuple):
    mi: torch.Tensor
    h_o: torch.Tensor
    h_o_given_x: torch.Tensor


def option_posterior(gate_logp: torch.Tensor, action_logp: torch.Tensor) -> torch.Tensor:
    """log p(o | s, a), (N, k), from log π_g(o | s) (N, k) and log π(a | s, o) (N, k)."""
    joint = gate_logp + action_logp
    return joint - torch.logsumexp(joint, dim=1, keepdim=True)


def mutual_information(gate_logp: torch.Tensor, action_logp: torch.Tensor,
                       columns: torch.Tensor | None = None) -> Information:
    """Î over the options; with ``columns`` (k,) bool, over those alone, the gate's probabilities
    renormalised over them (Î given that O is one of them)."""
    if columns is not None:
        gate_logp, action_logp = gate_logp[:, columns], action_logp[:, columns]
        gate_logp = gate_logp - torch.logsumexp(gate_logp, dim=1, keepdim=True)
    log_post = option_posterior(gate_logp, action_logp)
    post = log_post.exp()
    p_hat = post.mean(dim=0)
    h_o = -(p_hat * torch.log(p_hat.clamp_min(1e-12))).sum()
    h_o_x = -(post * log_post).sum(dim=1).mean()
    return Information(h_o - h_o_x, h_o, h_o_x)


def usage_shortfall(gate_logp: torch.Tensor, renormalise: bool = False) -> torch.Tensor:
    """KL(u ‖ p̄) of the uniform u over k options from the gate's mean p̄(o) = mean_s π_g(o | s).

    0 when every option is picked equally often, and unbounded as any one
    option's share goes to 0: its gradient on p̄(o) is 1 / (k p̄(o)), so it
    pulls hardest on the option that is dying and barely on the others, unlike
    Ĥ(O), whose pull −log p̄(o) grows only logarithmically. With
    ``renormalise`` the columns are some of the options (the task options
    beside the eigenoptions), and p̄ their shares among themselves: the
    others' total share is left free.
    """
    n, k = gate_logp.shape
    log_mean = torch.logsumexp(gate_logp, dim=0) - math.log(n)
    if renormalise:  # the columns are some of the options: their shares among themselves
        log_mean = log_mean - torch.logsumexp(log_mean, dim=0)
    return -(log_mean.mean() + math.log(k))


def categorical_kl(logp_old: torch.Tensor, logp_new: torch.Tensor) -> torch.Tensor:
    """KL(old ‖ new) over the last axis."""
    return (logp_old.exp() * (logp_old - logp_new)).sum(dim=-1)


def hierarchical_kl(gate_old, gate_new, opt_old, opt_new) -> tuple[torch.Tensor, torch.Tensor]:
    """Both sides of the thesis' lemma, per state.

    gate_*: (N, k) log π_g; opt_*: (N, k, A) log π(a | s, o). Returns
    (KL of the mixtures π(a|s) = Σ_o π_g π_o, the bound KL_g + Σ_o π_g,old KL_o).
    """
    mix_old = torch.logsumexp(gate_old.unsqueeze(-1) + opt_old, dim=1)
    mix_new = torch.logsumexp(gate_new.unsqueeze(-1) + opt_new, dim=1)
    lhs = categorical_kl(mix_old, mix_new)
    rhs = categorical_kl(gate_old, gate_new) + (gate_old.exp() * categorical_kl(opt_old, opt_new)).sum(dim=1)
    return lhs, rhs
