"""One TRHPO update (and TRPO, its one-option special case), plain code over tensors.

An update:

1. advantages from the current values: per-step option advantages, and
   segment-level gate advantages over the τ-step segments;
2. a trust-region step for the gate: importance-sampled surrogate over the
   decision steps plus λ·Î, minus η·KL(u ‖ p̄) of its mean usage p̄ from
   uniform, mean KL over decision states ≤ δ_g;
3. for each option in turn, with the parameters updated so far: surrogate over
   that option's own steps plus λ·Î, KL bound plain or adaptive ≤ δ;
4. the values fitted by regression, separately.

TRPO is the same with k = 1, no gate step and λ = 0: a single trust-region
step with plain GAE.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from . import eigenoptions
from .advantages import gate_gae, normalise, option_gae
from .config import TrainConfig
from .information import categorical_kl, hierarchical_kl, mutual_information, usage_shortfall
from .trust_region import StepResult, TrustRegionConfig, slices_of, trust_region_step


@dataclass
class Batch:
    """A rollout flattened to N = T·B steps, as tensors, with its advantages."""

    x: torch.Tensor  # (N, ...) network input
    actions: torch.Tensor  # (N,)
    options: torch.Tensor  # (N,)
    decisions: torch.Tensor  # (N,) bool
    logp_action: torch.Tensor  # (N,) behaviour log π(a | s, o)
    logp_option: torch.Tensor  # (N,) behaviour log π_g(o | s) at decisions
    adv_option: torch.Tensor  # (N,)
    ret_option: torch.Tensor  # (N,)
    adv_gate: torch.Tensor  # (N,), meaningful at decisions
    ret_gate: torch.Tensor  # (N,)
    learn: torch.Tensor  # (N,) bool: the step counts in its option's step (not an eigenoption's at its peak)
    explore: torch.Tensor  # (N,) bool: a step of an explore env, where a uniform draw stood in for the gate

    def rows(self, keep: torch.Tensor) -> Batch:
        """The steps where ``keep`` (N,) bool holds."""
        return Batch(**{f.name: getattr(self, f.name)[keep] for f in fields(self)})


def advantage_part(model, rollout, cfg: TrainConfig, phi: np.ndarray | None = None,
                   peaks: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """GAE of one rollout (T, B) under the current values, flattened to T·B steps.

    Parts of several rollouts of the same policy version can be computed as
    they arrive and joined by :func:`join_parts` into the update's batch.
    ``phi`` (n*n, m): the eigenfunctions of the eigenoptions, which follow the
    task options; their steps get on-option advantages of their intrinsic
    rewards (learner/eigenoptions.py); ``peaks`` (n*n, 2m), where each of them
    has nothing left to climb: its steps there are left out of its step.
    """
    t_len, b = rollout.actions.shape
    x = model.preprocess(rollout.obs.reshape(t_len * b, *rollout.obs.shape[2:]))
    with torch.no_grad():
        v = model.value(x).reshape(t_len, b, -1).double().numpy()
        vb = model.value(model.preprocess(rollout.bootstrap_obs)).double().numpy()
    opts = rollout.options
    v_gate, v_opt = v[..., 0], np.take_along_axis(v[..., 1:], opts[..., None], axis=2)[..., 0]
    boot_opt = vb[np.arange(b), 1 + rollout.bootstrap_option]
    boot_gate = np.where(rollout.bootstrap_decision, vb[:, 0], boot_opt)
    hier = cfg.algo == "trhpo"
    decisions = rollout.decisions if hier else np.zeros_like(rollout.decisions)
    rewards = rollout.rewards
    if cfg.shaping_weight and phi is not None:
        rewards = rewards + eigenoptions.shaping_rewards(rollout, phi, model.obs_kind, model.size, cfg.gamma,
                                                         cfg.shaping_weight)
    adv_o, ret_o = option_gae(rewards, rollout.terminated, rollout.truncated, decisions, v_opt, v_gate,
                              boot_gate if hier else boot_opt, cfg.gamma, cfg.gae_lambda)
    adv_g, ret_g = gate_gae(rewards, rollout.terminated, rollout.truncated, rollout.decisions, v_gate,
                            boot_gate, cfg.gamma, cfg.gae_lambda)
    learn = np.ones(rollout.options.shape, dtype=bool)
    if phi is not None and cfg.num_eigenoptions:
        adv_o, ret_o, learn = _with_eigenoptions(model, rollout, cfg, phi, peaks, v, vb, adv_o, ret_o)
    flat = lambda a: np.ascontiguousarray(a).reshape(-1)
    explore = np.broadcast_to(model.explore_envs(b)[None], (t_len, b))
    return {"x": x, "actions": flat(rollout.actions), "options": flat(opts), "decisions": flat(rollout.decisions),
            "logp_action": flat(rollout.logp_action), "logp_option": flat(rollout.logp_option),
            "adv_option": flat(adv_o), "ret_option": flat(ret_o), "adv_gate": flat(adv_g), "ret_gate": flat(ret_g),
            "learn": flat(learn), "explore": flat(explore)}


def _with_eigenoptions(model, rollout, cfg, phi, peaks, v, vb, adv_o, ret_o):
    """The option advantages and returns with the eigenoptions' steps replaced by their intrinsic ones, and
    which steps their option's step learns from: not an eigenoption's at a peak of its φ, where any action
    that stays is as good as another and would teach the neighbouring cells to stay too."""
    k = cfg.options
    r = eigenoptions.signed_rewards(eigenoptions.intrinsic_rewards(rollout, phi, model.obs_kind, model.size))
    column = np.where(rollout.options >= k, rollout.options - k, -1)
    adv_e, ret_e = eigenoptions.on_option_gae(r, v[..., 1 + k:], vb[:, 1 + k:], column, rollout.decisions,
                                              rollout.bootstrap_decision, rollout.terminated | rollout.truncated,
                                              cfg.eigenoption_gamma, cfg.gae_lambda)
    eigen = column >= 0
    learn = np.ones(column.shape, dtype=bool)
    if peaks is not None:
        learn = ~(eigen & peaks[eigenoptions.agent_cells(rollout, model.obs_kind, model.size),
                                np.maximum(column, 0)])
    return np.where(eigen, adv_e, adv_o), np.where(eigen, ret_e, ret_o), learn


def join_parts(parts: list[dict]) -> Batch:
    cat = {k: (torch.cat([p[k] for p in parts]) if k == "x" else np.concatenate([p[k] for p in parts]))
           for k in parts[0]}
    t = lambda k, dtype=torch.float32: torch.as_tensor(cat[k]).to(dtype)
    return Batch(x=cat["x"], actions=t("actions", torch.long), options=t("options", torch.long),
                 decisions=t("decisions", torch.bool), logp_action=t("logp_action"), logp_option=t("logp_option"),
                 adv_option=t("adv_option"), ret_option=t("ret_option"), adv_gate=t("adv_gate"),
                 ret_gate=t("ret_gate"), learn=t("learn", torch.bool), explore=t("explore", torch.bool))


def _taken(logp: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """(N, k, A) → (N, k): log-prob of each step's action under every option."""
    return logp.gather(2, actions.view(-1, 1, 1).expand(-1, logp.shape[1], 1)).squeeze(2)


def _step_stats(prefix: str, r: StepResult, n: int) -> dict:
    return {f"{prefix}.accepted": float(r.accepted), f"{prefix}.gain": r.surrogate_gain, f"{prefix}.kl": r.kl,
            f"{prefix}.backtracks": r.backtracks, f"{prefix}.samples": n}


def _usage_columns(model, cfg) -> torch.Tensor:
    """(k,) bool: the options whose usage the gate's usage term evens out. Closed ones are never missed."""
    columns = model.open_options.clone()
    if cfg.usage_over != "all":  # task, task-pull
        columns[cfg.options:] = False
    return columns


def _mi_columns(model, cfg) -> torch.Tensor | None:
    """(k,) bool: the options the MI term ranges over, or None for all (learner/information.py)."""
    if cfg.mi_options == "all":
        return None
    columns = torch.zeros(model.k, dtype=torch.bool)
    columns[:cfg.options] = True
    return columns


def gate_step(model, batch: Batch, opt_taken: torch.Tensor, gate_old: torch.Tensor, cfg) -> dict:
    dec = batch.decisions
    xd, od = batch.x[dec], batch.options[dec]
    adv = torch.as_tensor(normalise(batch.adv_gate[dec].numpy()))
    old_d = gate_old[dec]
    mi_columns = _mi_columns(model, cfg)

    def surrogate():
        g = model.gate_logp(batch.x)
        ratio = torch.exp(g[dec].gather(1, od[:, None]).squeeze(1) - batch.logp_option[dec])
        taken = opt_taken if cfg.mi_over == "state_action" else torch.zeros_like(opt_taken)
        out = (ratio * adv).mean() + cfg.mi_weight * mutual_information(g, taken, mi_columns).mi
        if cfg.usage_weight > 0:  # an option the gate stops picking gets no experience and never recovers
            out = out - cfg.usage_weight * usage_shortfall(g[dec][:, _usage_columns(model, cfg)],
                                                             cfg.usage_over == "task")
        return out

    def kl():
        return categorical_kl(old_d, model.gate_logp(xd)).mean()

    every = cfg.fisher_subsample
    result = trust_region_step(slices_of(model.gate.member_parameters(0)), surrogate, kl,
                               TrustRegionConfig(cfg.delta_gate, cfg.damping, cfg.cg_iters, 0.5, cfg.max_backtracks,
                                                 cfg.damped_step),
                               fisher_logp_fn=lambda: (model.gate_logp(xd[::every]), None))
    return _step_stats("gate", result, int(dec.sum()))


def option_step(model, o: int, batch: Batch, gate_now: torch.Tensor, opt_old: torch.Tensor, taken: torch.Tensor,
                cfg, tr) -> dict:
    """Trust-region step of option ``o``; ``taken`` (N, k), log π(a_t | s_t, o') under the current
    options, is read for the MI term and its column ``o`` refreshed after the step."""
    mine = (batch.options == o) & batch.learn
    n = int(mine.sum())
    if n == 0 or (o >= cfg.options and cfg.eigen_learning == "off"):  # eigenoptions held still take no step
        return _step_stats(f"option{o}", StepResult(False, 0.0, 0.0, 0.0, 0, 0.0), 0)
    adv = torch.as_tensor(normalise(batch.adv_option[mine].numpy()))
    acts = batch.actions
    others = taken
    column = torch.arange(others.shape[1]) == o
    x_mine, old_mine = batch.x[mine], opt_old[mine, o]
    # Î(O; S) ignores the options; an eigenoption's reward makes it distinct already (learner/eigenoptions.py)
    use_mi = cfg.mi_weight > 0 and model.k > 1 and cfg.mi_over == "state_action" and o < cfg.options
    beta = cfg.entropy_weight if o < cfg.options else cfg.eigenoption_entropy_weight
    mi_columns = _mi_columns(model, cfg)

    def surrogate():
        if use_mi:
            full = model.option_logp(batch.x, o)
            lp = full.gather(1, acts[:, None]).squeeze(1)
            mi = mutual_information(gate_now, torch.where(column, lp[:, None], others), mi_columns).mi
            lp_mine, full_mine = lp[mine], full[mine]
        else:
            mi = 0.0
            full_mine = model.option_logp(x_mine, o)
            lp_mine = full_mine.gather(1, acts[mine][:, None]).squeeze(1)
        ratio = torch.exp(lp_mine - batch.logp_action[mine])
        out = (ratio * adv).mean() + cfg.mi_weight * mi
        if beta > 0:  # mean entropy of π(· | s, o) over o's states
            out = out - beta * (full_mine.exp() * full_mine).sum(-1).mean()
        return out

    every = slice(None, None, cfg.fisher_subsample)
    if cfg.kl_bound == "adaptive":
        weight = gate_now[:, o].exp()

        def kl():
            return (weight * categorical_kl(opt_old[:, o], model.option_logp(batch.x, o))).mean()

        def fisher_logp():
            return model.option_logp(batch.x[every], o), weight[every]
    else:
        def kl():
            return categorical_kl(old_mine, model.option_logp(x_mine, o)).mean()

        def fisher_logp():
            return model.option_logp(x_mine[every], o), None

    result = trust_region_step(slices_of(model.options.member_parameters(o)), surrogate, kl, tr,
                               fisher_logp_fn=fisher_logp)
    if result.accepted and use_mi:
        with torch.no_grad():
            taken[:, o] = model.option_logp(batch.x, o).gather(1, acts[:, None]).squeeze(1)
    return _step_stats(f"option{o}", result, n)


def fit_values(model, optimiser, batch: Batch, cfg: TrainConfig, generator: torch.Generator) -> float:
    """Regress V(s, o_t) on option returns and V_g(s) on gate returns (decision steps)."""
    n = batch.x.shape[0]
    dec = (batch.decisions & ~batch.explore).float()  # the gate's values: its own decisions only
    losses = []
    for _ in range(cfg.value_epochs):
        for idx in torch.randperm(n, generator=generator).split(cfg.value_minibatch):
            v = model.value(batch.x[idx])
            v_opt = v.gather(1, 1 + batch.options[idx, None]).squeeze(1)
            loss = ((v_opt - batch.ret_option[idx]) ** 2).mean()
            if cfg.algo == "trhpo":
                w = dec[idx]
                loss = loss + (w * (v[:, 0] - batch.ret_gate[idx]) ** 2).sum() / w.sum().clamp_min(1)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(loss.item())
    return float(np.mean(losses))


def policy_update(model, batch: Batch, cfg: TrainConfig) -> dict:
    """The trust-region steps of the gate and of each option, and their diagnostics; the values stay.

    The acting policy is final once this returns, so a distributed learner
    can broadcast it and fit the values while the actors collect.
    """
    tr = TrustRegionConfig(cfg.max_kl, cfg.damping, cfg.cg_iters, 0.5, cfg.max_backtracks, cfg.damped_step)
    # keypoints encoders: centres from the first batch, positions' running statistics (an eigenoption that takes
    # no step, or whose --eigen-calibration is first, keeps the first batch's: learner/eigenoptions.py)
    model.calibrate(batch.x, hold_eigenoptions=cfg.eigen_learning == "off" or cfg.eigen_calibration == "first")
    with torch.no_grad():
        gate_old = model.gate_logp(batch.x)
        opt_old = model.option_logp(batch.x)
    stats: dict = {}
    # the explore envs' steps serve the eigenoptions' own steps alone: the gate did not choose there
    keep = ~batch.explore
    own = batch if bool(keep.all()) else batch.rows(keep)
    gate_old_own, opt_old_own = (gate_old, opt_old) if own is batch else (gate_old[keep], opt_old[keep])
    taken = _taken(opt_old_own, own.actions)  # the gate step leaves the options as they are
    if cfg.algo == "trhpo" and model.k > 1:
        stats.update(gate_step(model, own, taken, gate_old_own, cfg))
    with torch.no_grad():
        gate_now = model.gate_logp(batch.x)
    gate_now_own = gate_now if own is batch else gate_now[keep]
    every_taken = taken if own is batch else _taken(opt_old, batch.actions)  # an eigenoption's step has no Î term
    for o in range(model.k):
        if o < cfg.options:
            stats.update(option_step(model, o, own, gate_now_own, opt_old_own, taken, cfg, tr))
        else:
            stats.update(option_step(model, o, batch, gate_now, opt_old, every_taken, cfg, tr))
    stats.update(diagnostics(model, own, gate_old_own, opt_old_own, cfg))
    if own is not batch:
        stats["explore_steps"] = float(batch.explore.sum())
    return stats


@torch.no_grad()
def diagnostics(model, batch: Batch, gate_old, opt_old, cfg) -> dict:
    gate_new, opt_new = model.gate_logp(batch.x), model.option_logp(batch.x)
    info = mutual_information(gate_new, _taken(opt_new, batch.actions))
    lhs, rhs = hierarchical_kl(gate_old, gate_new, opt_old, opt_new)
    usage = torch.bincount(batch.options, minlength=model.k).double() / batch.options.numel()
    ent = lambda lp: -(lp.exp() * lp).sum(-1).mean().item()
    out = {"mi": info.mi.item(), "h_o": info.h_o.item(), "h_o_given_x": info.h_o_given_x.item(),
           "usage_shortfall": (usage_shortfall(gate_new[batch.decisions][:, _usage_columns(model, cfg)],
                                                cfg.usage_over == "task").item()
                               if batch.decisions.any() else 0.0),
           "kl_hier": lhs.mean().item(), "kl_hier_bound": rhs.mean().item(),
           "usage_entropy": float(-(usage[usage > 0] * usage[usage > 0].log()).sum()) + 0.0,  # + 0.0: no "-0.0" for k=1
           "entropy_option": ent(opt_new.gather(1, batch.options.view(-1, 1, 1).expand(-1, 1, opt_new.shape[2]))
                                 .squeeze(1)),
           "entropy_gate": ent(gate_new)}
    out.update({f"usage{o}": float(u) for o, u in enumerate(usage)})
    return out
