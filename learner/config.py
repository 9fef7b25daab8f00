"""All hyperparameters of a training run, in one dataclass."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from protocol.models import check_encoder

ALGOS = ("trpo", "trhpo")
KL_BOUNDS = ("plain", "adaptive")


# Settings that plain TRPO never reads (its one option has no gate and no Î term), so two TRPO
# configs that differ only in these train the same policy.
UNUSED_BY_TRPO = ("mi_weight", "mi_over", "gate_max_kl", "usage_weight")

# Settings added after configs were first saved (checkpoints, run folders), with the value those older
# runs trained with: a saved config that lacks one means this.
PREDATING = {"usage_weight": 0.0}  # the gate had no usage term


@dataclass
class TrainConfig:
    # environment
    size: int | None = 16
    mode: str = "stochastic"
    obs: str = "onehot"
    layout: str = "thesis"
    max_steps: int | None = None  # episode step limit; None: the env's default (10 × free cells)
    # algorithm
    algo: str = "trhpo"
    options: int = 4  # k; TRPO uses one
    option_duration: int = 8  # τ: the gate decides every τ steps
    # λ on Î(O; X). n=16 stochastic onehot (keypoints), 3 seeds, mean usage entropy at 3M: λ=0 0.50
    # (seed 0), 0.01 0.92, 0.05 1.02, 0.1 1.18, with the target reached at 1.0 to 1.4M steps. Below 5%
    # of the steps: 0.01 left one option on seed 1 and two on seed 2, 0.05 one on seeds 0 and 1, 0.1
    # one on seed 1 (at 2.4%). 0.3 is no cure: seed 1 still dropped two, and seeds 1 and 2 missed the
    # target (2.15x and 2.27x optimal at 3M). bench/learning.py; issue #3's notes.
    mi_weight: float = 0.1
    # η on KL(u ‖ p̄) in the gate's objective: u uniform over the k options, p̄ the gate's mean choice
    # over the batch's decision states. Its pull on p̄(o) is 1/(k p̄(o)), so it acts on an option that is
    # dying, which λ·Î does not stop (learner/information.py). n=16 stochastic onehot (keypoints), λ=0.1,
    # share of the rarest option over the last 10 updates at 3M, seeds 0, 1, 2: η=0 0.111, 0.024, 0.115;
    # η=0.3 0.040, 0.155 (seed 2 stopped at 0.8M); η=1 0.192, 0.196, 0.180. Near even usage its pull cancels,
    # and on onehot it cost no learning speed: η=1 reached the n=16 target at 1.23M, 1.27M, 0.86M steps
    # (η=0: 1.27M, 1.19M, 1.43M). From rgb (seed 0) it was slower: 1.56M against 1.06M.
    usage_weight: float = 1.0
    entropy_weight: float = 0.0  # β on the mean entropy of each option's action distribution over its states
    mi_over: str = "state_action"  # X = (s, a) as in the thesis; "state": Î(O; S) of the gate alone
    # δ of each option (and of TRPO's policy). 0.01, not 0.02: on n=16 stochastic onehot TRHPO reached
    # steps/opt 2.37 and 2.15 at 3M (seeds 0, 1; success 1.00) against 5.82 and 18.5 with 0.02; larger
    # steps (0.05, or the undamped step length) learned slower: the advantages are noisy, and big steps
    # make the options deterministic too early.
    max_kl: float = 0.01
    gate_max_kl: float | None = None  # δ_g; None: same as max_kl
    kl_bound: str = "plain"  # plain: mean KL_o over o's states; adaptive: E_s[π_g(o|s) KL_o(s)]
    damping: float = 0.1
    damped_step: bool = True  # step length from sᵀ(F + damping·I)s as baselines' TRPO; False: sᵀFs (trust_region)
    cg_iters: int = 10
    fisher_subsample: int = 5  # Fisher-vector products on every 5th sample, as OpenAI baselines' TRPO does
    max_backtracks: int = 10
    # the n=16 targets of bench/learning.py were met at 0.95 (README, 'Training in one process')
    gamma: float = 0.95
    gae_lambda: float = 0.95
    value_lr: float = 1e-3
    value_epochs: int = 5
    value_minibatch: int = 2048
    hidden: tuple[int, ...] = (64, 64)
    channels: int = 16
    encoder: str | None = None  # mlp, cnn or keypoints; None: mlp for coords, keypoints for onehot and rgb
    # run
    num_envs: int = 64
    batch_steps: int = 4096  # env steps per update (num_envs × rollout length)
    total_steps: int = 3_000_000  # the budget; bench/learning.py's n=16 runs had 3M
    eval_every: int = 10  # updates between evaluations, as bench/learning.py's n=16 runs
    eval_episodes: int = 256
    eval_greedy: bool = False  # also evaluate the greedy policy (argmax of gate and options): greedy_* figures
    seed: int = 0
    # torch threads of this process. 1: alone it is a little slower than 2, but beside any busy process
    # 2 threads collapse on libgomp's spin-waits, and 1 does not (bench/threads.py)
    threads: int = 1

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {', '.join(ALGOS)}; got {self.algo!r}")
        if self.mi_over not in ("state_action", "state"):
            raise ValueError(f"mi_over must be state_action or state; got {self.mi_over!r}")
        if self.kl_bound not in KL_BOUNDS:
            raise ValueError(f"kl_bound must be one of {', '.join(KL_BOUNDS)}; got {self.kl_bound!r}")
        if self.encoder is not None:
            check_encoder(self.obs, self.encoder)
        if self.algo == "trpo":
            self.options = 1
        checks = {
            "options": self.options >= 1, "option_duration": self.option_duration >= 1,
            "mi_weight": self.mi_weight >= 0, "usage_weight": self.usage_weight >= 0,
            "entropy_weight": self.entropy_weight >= 0, "max_kl": self.max_kl > 0,
            "gate_max_kl": self.gate_max_kl is None or self.gate_max_kl > 0,
            "gamma": 0 < self.gamma <= 1, "gae_lambda": 0 <= self.gae_lambda <= 1,
            "num_envs": self.num_envs >= 1, "fisher_subsample": self.fisher_subsample >= 1,
            "threads": self.threads >= 1, "eval_every": self.eval_every >= 1,
            "batch_steps": self.batch_steps >= self.num_envs and self.batch_steps % self.num_envs == 0,
            "total_steps": self.total_steps >= self.batch_steps, "eval_episodes": self.eval_episodes >= 1,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"invalid setting(s): {', '.join(f'{b}={getattr(self, b)!r}' for b in bad)}"
                             " (batch_steps must be a multiple of num_envs and <= total_steps)")

    @property
    def rollout_length(self) -> int:
        return self.batch_steps // self.num_envs

    @property
    def delta_gate(self) -> float:
        return self.max_kl if self.gate_max_kl is None else self.gate_max_kl

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d
