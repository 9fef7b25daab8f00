"""Advantage estimates for options (per step) and for the gate (per segment).

Arrays are (T, B): time along the first axis, environments along the second.
An episode ends after step t when ``terminated[t]`` (value 0 beyond) or
``truncated[t]`` (cut by the step limit: the value beyond is taken as the
value of s_t itself, since the final observation is not carried).

Options: step t belongs to the active option o_t. Its
GAE(γ, λ) chain runs within the option's segment; where the segment ends at a
decision state s_{t+1}, what follows is the gate's choice, so it bootstraps
with V_g(s_{t+1}) and the chain is cut. Without decisions (TRPO) this is
plain GAE.

Gate: segment k starts at decision step t_k and runs to the next decision or
the episode's end. Its return is R_k = Σ_u γ^u r_{t_k+u}, its discount γ^len_k,
δ_k = R_k + γ^len_k V_g(next decision state) − V_g(s_{t_k}), and
A_k = δ_k + λ γ^len_k A_{k+1} within an episode.
"""

from __future__ import annotations

import numpy as np


def option_gae(rewards, terminated, truncated, decisions, v_option, v_gate, boot_value, gamma, lam):
    """Per-step advantages and value targets of the active options.

    v_option[t] = V(s_t, o_t), v_gate[t] = V_g(s_t); ``boot_value`` (B,) is the
    value of the state after the last step (V_g there if it is a decision,
    else V of the continuing option). Returns (advantages, returns).
    """
    t_len = rewards.shape[0]
    adv = np.zeros(rewards.shape, dtype=np.float64)
    v_next = np.asarray(boot_value, dtype=np.float64).copy()
    a_next = np.zeros_like(v_next)
    for t in reversed(range(t_len)):
        v_next = np.where(terminated[t], 0.0, np.where(truncated[t], v_option[t], v_next))
        a_next = np.where(terminated[t] | truncated[t], 0.0, a_next)
        adv[t] = rewards[t] + gamma * v_next - v_option[t] + gamma * lam * a_next
        # the step before t sees s_t next; if t was a decision, its chain stops here
        v_next = np.where(decisions[t], v_gate[t], v_option[t])
        a_next = np.where(decisions[t], 0.0, adv[t])
    return adv, adv + v_option


def gate_gae(rewards, terminated, truncated, decisions, v_gate, boot_value, gamma, lam):
    """Segment-level advantages of the gate, stored at each segment's decision step.

    ``boot_value`` (B,) values the state after the last step (for a segment
    cut by the end of the batch). Returns (advantages, returns), zero off
    decision steps.
    """
    t_len = rewards.shape[0]
    adv = np.zeros(rewards.shape, dtype=np.float64)
    ret_sum = np.zeros(rewards.shape[1])  # discounted rewards from t to the segment's end
    disc = np.ones(rewards.shape[1])  # γ^(steps from t to the segment's end)
    v_end = np.asarray(boot_value, dtype=np.float64).copy()  # value where the segment ends
    a_next = np.zeros(rewards.shape[1])  # advantage of the following segment
    for t in reversed(range(t_len)):
        ended = terminated[t] | truncated[t]
        ret_sum = np.where(ended, 0.0, ret_sum)
        disc = np.where(ended, 1.0, disc)
        v_end = np.where(terminated[t], 0.0, np.where(truncated[t], v_gate[t], v_end))
        a_next = np.where(ended, 0.0, a_next)
        ret_sum = rewards[t] + gamma * ret_sum
        disc = gamma * disc
        a_here = ret_sum + disc * v_end - v_gate[t] + lam * disc * a_next
        adv[t] = np.where(decisions[t], a_here, 0.0)
        # a decision at t starts a new segment for the steps before it
        ret_sum = np.where(decisions[t], 0.0, ret_sum)
        v_end = np.where(decisions[t], v_gate[t], v_end)
        a_next = np.where(decisions[t], a_here, a_next)
        disc = np.where(decisions[t], 1.0, disc)
    return adv, np.where(decisions, adv + v_gate, 0.0)


def normalise(x: np.ndarray) -> np.ndarray:
    if x.size < 2:
        return x - x.mean() if x.size else x
    return (x - x.mean()) / (x.std() + 1e-8)
