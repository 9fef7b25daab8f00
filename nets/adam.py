"""Adam in plain tensor code, for a process that must start fast.

``torch.optim.Optimizer.__init__`` is wrapped by ``torch._disable_dynamo``, so
building the first ``torch.optim`` optimiser imports ``torch._dynamo``, which
costs about as much as importing torch itself: most of a restarted learner's
time to its first update (docs/results.md, "Faults and hostile input"). This
class does what ``torch.optim.Adam`` (no weight decay, no amsgrad, on CPU: the
single-tensor path) does, operation for operation, so the same seed trains the
same weights; tests/test_adam.py checks it against torch.optim.Adam. Its
``state_dict`` has torch's layout, so checkpoints written with either load
into either.
"""

from __future__ import annotations

import torch


class Adam:
    """``zero_grad``, ``step``, ``state_dict``, ``load_state_dict`` of torch.optim.Adam(params, lr, betas, eps)."""

    def __init__(self, params, lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        self.params = list(params)
        if not self.params:
            raise ValueError("Adam got an empty parameter list")
        if not lr >= 0 or not eps >= 0 or not all(0 <= b < 1 for b in betas):
            raise ValueError(f"Adam: lr and eps must be >= 0 and betas in [0, 1); got {lr=}, {betas=}, {eps=}")
        self.lr, self.betas, self.eps = float(lr), (float(betas[0]), float(betas[1])), float(eps)
        self.state: dict[int, dict[str, torch.Tensor]] = {}  # index in params -> step, exp_avg, exp_avg_sq

    def zero_grad(self) -> None:
        """Gradients to None, as torch's default ``set_to_none=True``: a parameter without one is not stepped."""
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        beta1, beta2 = self.betas
        for i, p in enumerate(self.params):
            if p.grad is None:
                continue
            if p.grad.is_sparse:
                raise ValueError("Adam does not take sparse gradients")
            s = self.state.get(i)
            if s is None:
                s = self.state[i] = {"step": torch.tensor(0.0, dtype=torch.float32),
                                     "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                                     "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format)}
            grad, exp_avg, exp_avg_sq = p.grad, s["exp_avg"], s["exp_avg_sq"]
            s["step"] += 1
            exp_avg.lerp_(grad, 1 - beta1)
            exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            step = s["step"].item()
            # the bias corrections in Python floats (double), as torch computes them
            step_size = self.lr / (1 - beta1 ** step)
            denom = (exp_avg_sq.sqrt() / (1 - beta2 ** step) ** 0.5).add_(self.eps)
            p.addcdiv_(exp_avg, denom, value=-step_size)

    def state_dict(self) -> dict:
        """torch.optim's layout: ``state`` by parameter index, one ``param_groups`` entry."""
        group = {"lr": self.lr, "betas": self.betas, "eps": self.eps, "weight_decay": 0, "amsgrad": False,
                 "maximize": False, "foreach": None, "capturable": False, "differentiable": False, "fused": None,
                 "decoupled_weight_decay": False, "params": list(range(len(self.params)))}
        return {"state": {i: {k: v.clone() for k, v in s.items()} for i, s in self.state.items()},
                "param_groups": [group]}

    def load_state_dict(self, state: dict) -> None:
        """A state from this class or from torch.optim.Adam over the same parameters (ValueError otherwise)."""
        groups = state.get("param_groups", [])
        if len(groups) != 1 or len(groups[0].get("params", ())) != len(self.params):
            raise ValueError(f"Adam state for {[len(g.get('params', ())) for g in groups]} parameters in "
                             f"{len(groups)} groups; this optimiser has {len(self.params)} in one")
        group = groups[0]
        if group.get("weight_decay", 0) or group.get("amsgrad", False) or group.get("maximize", False):
            raise ValueError("Adam state with weight decay, amsgrad or maximize: this Adam has none of them")
        index = {pid: i for i, pid in enumerate(group["params"])}
        loaded = {}
        for pid, s in state["state"].items():
            i = index[pid]
            p = self.params[i]
            if s["exp_avg"].shape != p.shape:
                raise ValueError(f"Adam state of parameter {i}: shape {tuple(s['exp_avg'].shape)}, "
                                 f"the parameter's {tuple(p.shape)}")
            loaded[i] = {"step": torch.as_tensor(s["step"], dtype=torch.float32).clone(),
                         "exp_avg": s["exp_avg"].to(p.dtype).clone(), "exp_avg_sq": s["exp_avg_sq"].to(p.dtype).clone()}
        self.lr, self.betas, self.eps = float(group["lr"]), tuple(map(float, group["betas"])), float(group["eps"])
        self.state = loaded
