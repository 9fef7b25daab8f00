"""All hyperparameters of a training run, in one dataclass."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from actors.fourrooms import WorldConfig
from plumbing.flags import setting
from protocol.models import EIGEN_STARTS, EIGEN_STOPS, EIGEN_VIEWS, TASK_STOPS, check_encoder

from .eigenoptions import ROTATIONS as EIGEN_ROTATIONS

EIGEN_LEARNING = ("on", "off")  # whether the eigenoptions' policies take steps (learner/eigenoptions.py)
EIGEN_CALIBRATIONS = ("running", "first")  # the eigenoptions' keypoints statistics (learner/eigenoptions.py)

ALGOS = ("trpo", "trhpo")
EIGEN_SOURCES = ("none", "exact", "learned")
KL_BOUNDS = ("plain", "adaptive")
EIGEN_USES = ("options", "inputs", "both")
USAGE_OVER = ("all", "task", "task-pull")
MI_OPTIONS = ("all", "task")


# Settings that plain TRPO never reads (its one option has no gate and no Î term), so two TRPO
# configs that differ only in these train the same policy.
UNUSED_BY_TRPO = ("mi_weight", "mi_over", "gate_max_kl", "usage_weight", "usage_over", "usage_after")

# Settings that act on eigenoptions alone: runs without eigenoptions train alike whatever they hold
# (learner/runs.py), so their defaults may change without making older runs of that kind differ.
EIGEN_ONLY = ("eigen_calibration", "eigen_entropy_weight", "eigen_explore")

# Settings added after configs were first saved (checkpoints, run folders), with the value those older
# runs trained with: a saved config that lacks one means this.
PREDATING = {"usage_weight": 0.0,  # the gate had no usage term
             "eigenoptions": "none", "eigenfunctions": 2, "spectral_weights": None,  # nor eigenoptions
             "usage_over": "all", "actors": 1,
             "eigen_gamma": None, "eigen_entropy_weight": None,  # the eigenoptions' returns were discounted by gamma
             "shaping_weight": 0.0,  # no Laplacian shaping
             "eigen_uses": "options",  # φ drove eigenoptions only
             "train_max_steps": None,  # the training envs had the evaluation's step limit
             "eigen_stop": "tau",  # eigenoptions ran their τ steps
             "eigen_start": "anywhere",  # the gate could start an eigenoption in any cell
             "usage_task_below": None, "usage_after": "task",  # the usage term kept its options to the end
             "mi_options": "all", "mi_after": "all", "gate_max_kl_after": None,  # and so did the MI term, δ_g
             "task_stop": "tau",  # task options ran their τ steps
             "eigen_stop_after": None, "eigen_start_after": None, "entropy_weight_after": None,
             "eigen_rules_below": None, "eigen_entropy_weight_after": None,  # and eigen_stop, eigen_start, the
             # eigenoptions' entropy weight held to the end
             "eigen_duration": 0, "eigen_duration_after": None,  # eigenoptions ran the gate's τ
             "eigen_view": "full",  # and read the whole observation
             "eigen_learning": "on", "eigen_learning_after": None,  # and learned to the end
             "eigen_calibration": "running",  # their keypoints' statistics followed every batch
             "eigen_explore": 0.0}  # the gate chose in every env


@dataclass
class TrainConfig:
    """Every setting of a training run. The world's fields are the shared ``WorldConfig``'s (same
    defaults, same flags); the others make the flags of ``learner.local`` and ``python -m learner``.
    Why each default is what it is: docs/results.md, "Training defaults"."""

    # the world (flags: actors.fourrooms.WorldConfig)
    size: int | None = WorldConfig.size
    mode: str = WorldConfig.mode
    obs: str = WorldConfig.obs
    layout: str = WorldConfig.layout
    max_steps: int | None = WorldConfig.max_steps
    train_max_steps: int | None = WorldConfig.train_max_steps
    # algorithm
    algo: str = setting("trhpo", "trpo, or trhpo: a gate over options", choices=ALGOS)
    options: int = setting(4, "k, number of options (TRHPO; TRPO has one)")
    option_duration: int = setting(8, "tau, steps between gate decisions (the weights carry it to the actors)")
    mi_weight: float = setting(0.1, "lambda, weight of the mutual information I(O; X) in the objectives")
    usage_weight: float = setting(1.0, "eta, weight of KL(uniform || gate's mean option choice) subtracted from "
                                       "the gate's objective (it revives dying options)")
    usage_over: str = setting("all", "options the usage term keeps near uniform: all open ones; task: the task "
                                     "options among themselves (their shares renormalised; the eigenoptions' share "
                                     "is free); task-pull: uniform over the task options alone, which pulls the "
                                     "eigenoptions' share down", choices=USAGE_OVER)
    usage_task_below: float | None = setting(None, "with --usage-over all and eigenoptions: from the first "
                                                   "evaluation at success >= 0.95 and steps/optimal <= this, the "
                                                   "usage term covers the task options alone (--usage-after), so "
                                                   "the eigenoptions' share is freed once the policy is good; "
                                                   "default: never")
    usage_after: str = setting("task", "what --usage-task-below switches the usage term to: task or task-pull "
                                       "(as --usage-over)", choices=USAGE_OVER[1:])
    eigenoptions: str = setting("none", "source of the eigenfunctions whose eigenoptions join the task options "
                                        "(learner/eigenoptions.py): none, exact (the room's Laplacian) or learned "
                                        "(a spectral worker's network, --spectral-weights)",
                                choices=EIGEN_SOURCES)
    eigenfunctions: int = setting(2, "m: eigenfunctions used, two eigenoptions each (+phi_i and -phi_i)")
    eigen_directions: int = setting(0, "D: 0 uses phi_1..phi_m as they are; D >= 2 replaces phi_1 and phi_2 by D "
                                       "unit directions of their plane, 180/D degrees apart, two eigenoptions each "
                                       "(learner/eigenoptions.py plane_directions): on n=36 lambda_2 = lambda_3, so "
                                       "which rotation of that pair a network learns is arbitrary")
    eigen_rotation: str = setting("none", "none uses phi_1, phi_2 as learned; varimax turns them in their plane to "
                                          "the rotation that maximises the sum of their fourth powers "
                                          "(learner/eigenoptions.py varimax_pair), before --eigen-directions: on "
                                          "n=36 lambda_2 = lambda_3, and varimax picks the pair that climbs to the "
                                          "four corners whatever rotation a network learned",
                                  choices=EIGEN_ROTATIONS)
    eigen_uses: str = setting("options", "what the eigenfunctions of --eigenoptions drive: options (2m eigenoptions "
                                         "join the gate's choice), inputs (every network also reads phi of the "
                                         "agent's and the goal's cell; no eigenoptions), or both",
                              choices=EIGEN_USES)
    spectral_weights: str | None = setting(None, "learned: a spectral worker's published weights file "
                                                 "(runs/<run-id>/spectral/weights.bin); the learner service "
                                                 "without it follows weights/spectral live")
    shaping_weight: float = setting(0.0, "kappa: potential-based shaping of the task reward by the eigenfunctions, "
                                         "Phi(s, g) = -kappa ||phi(s) - phi(g)|| over the --eigenfunctions "
                                         "of --eigenoptions (learner/eigenoptions.py); 0: off")
    entropy_weight: float = setting(0.0, "beta, weight of the mean entropy of each option's actions over its states")
    entropy_weight_after: float | None = setting(None, "what --usage-task-below switches --entropy-weight to once "
                                                       "the policy is good (default: unchanged)")
    eigen_stop: str = setting("tau", "when an eigenoption ends (learner/eigenoptions.py): tau, at the gate's next "
                                     "decision like a task option; no-raise, also after its first step that does "
                                     "not raise its phi (a bump into a wall, a step down), so the gate decides at "
                                     "the next step", choices=EIGEN_STOPS)
    eigen_duration: int = setting(0, "tau_e, steps an eigenoption runs before the gate decides again, unless "
                                     "--eigen-stop ends it first (learner/eigenoptions.py): a longer commitment "
                                     "carries the agent further before the first task reward; 0: tau")
    eigen_duration_after: int | None = setting(None, "what the switch of --eigen-stop-after/--eigen-start-after "
                                                     "sets --eigen-duration to; default: unchanged")
    task_stop: str = setting("tau", "when a task option ends: tau, at the gate's next decision; bump, also "
                                    "after a step that leaves the agent in its cell (into a wall), so the gate "
                                    "decides at the next step", choices=TASK_STOPS)
    eigen_start: str = setting("anywhere", "where the gate may choose an eigenoption (learner/eigenoptions.py): "
                                           "anywhere; climbing, only in cells where one of its steps raises its "
                                           "phi (Machado et al.'s initiation set), not on a peak of it",
                               choices=EIGEN_STARTS)
    eigen_view: str = setting("full", "what an eigenoption's policy reads (learner/eigenoptions.py): full, the "
                                      "whole observation, as a task option; agent, the agent's part alone (its "
                                      "reward, the change of phi at the agent's cell, does not depend on the "
                                      "goal); coords or onehot", choices=EIGEN_VIEWS)
    eigen_learning: str = setting("on", "whether the eigenoptions' policies take trust-region steps: on; off, "
                                        "never (an ablation: they act as initialised)", choices=EIGEN_LEARNING)
    eigen_learning_after: str | None = setting(None, "what --usage-task-below switches --eigen-learning to once "
                                                     "the policy is good: off, so that the eigenoptions keep what "
                                                     "they learned while the gate used them all; default: "
                                                     "unchanged", choices=EIGEN_LEARNING[1:])
    eigen_calibration: str = setting("first", "the eigenoptions' keypoints standardisation (nets/keypoints.py): "
                                              "first, set by the first batch and then held, so that an "
                                              "eigenoption's inputs do not drift as the state distribution "
                                              "narrows; running, moved by every batch as the other networks'",
                                     choices=EIGEN_CALIBRATIONS)
    eigen_stop_after: str | None = setting(None, "what --usage-task-below switches --eigen-stop to once the "
                                                 "policy is good: no-raise (from tau); default: unchanged",
                                           choices=EIGEN_STOPS[1:])
    eigen_start_after: str | None = setting(None, "what --usage-task-below switches --eigen-start to once the "
                                                  "policy is good: climbing (from anywhere); default: unchanged",
                                            choices=EIGEN_STARTS[1:])
    eigen_rules_below: float | None = setting(None, "with --eigen-stop-after or --eigen-start-after: they come in "
                                                    "from the first evaluation at success >= 0.95 and "
                                                    "steps/optimal <= this; default: at --usage-task-below's switch")
    eigen_entropy_weight: float = setting(0.3, "beta of the eigenoptions (in place of --entropy-weight): it keeps "
                                               "them trying the step that climbs where their field bumps a wall; "
                                               "bench.eigenoptions runs n=36 with 0.01 (learner/eigenoptions.py)")
    eigen_explore: float = setting(0.0625, "share of each actor's envs (its last ones) where an eigenoption drawn "
                                           "uniformly stands in for the gate's choice, so that every eigenoption "
                                           "keeps acting in every cell; their steps train the eigenoptions alone; "
                                           "0 turns it off; read only with eigenoptions (learner/eigenoptions.py)")
    eigen_entropy_weight_after: float | None = setting(None, "what --usage-task-below switches "
                                                             "--eigen-entropy-weight to once the policy is good "
                                                             "(default: unchanged)")
    mi_over: str = setting("state_action", "X of the mutual information: (s, a) as in the thesis, or s alone "
                                           "(the gate's I(O; S))", choices=("state_action", "state"))
    mi_options: str = setting("all", "options the mutual information ranges over: all open ones; task: the task "
                                     "options among themselves (the gate's probabilities renormalised over them), "
                                     "so its H(O) no longer pulls the eigenoptions' share up", choices=MI_OPTIONS)
    mi_after: str = setting("all", "what --usage-task-below switches --mi-options to once the policy is good: "
                                   "all (unchanged) or task", choices=MI_OPTIONS)
    max_kl: float = setting(0.01, "delta, KL bound of each option (and of TRPO's policy)")
    gate_max_kl: float | None = setting(None, "delta_g, the gate's KL bound (default: --max-kl)")
    gate_max_kl_after: float | None = setting(None, "what --usage-task-below switches --gate-max-kl to once the "
                                                    "policy is good (default: unchanged)")
    kl_bound: str = setting("plain", "plain: mean KL_o over o's states; adaptive: E_s[pi_g(o|s) KL_o(s)]",
                            choices=KL_BOUNDS)
    damping: float = setting(0.1, "added to the Fisher matrix's diagonal in the conjugate-gradient solve")
    damped_step: bool = setting(True, "step length from the damped curvature s^T(F + damping I)s, as baselines' "
                                      "TRPO; --no-damped-step: from s^T F s, the whole trust region")
    cg_iters: int = setting(10, "conjugate-gradient iterations per trust-region step")
    fisher_subsample: int = setting(5, "Fisher-vector products use every n-th sample (as OpenAI baselines' TRPO)")
    max_backtracks: int = setting(10, "line-search halvings before a step is refused")
    gamma: float = setting(0.95, "discount")
    eigen_gamma: float = setting(0.8, "discount of the eigenoptions' intrinsic returns (learner/eigenoptions.py): "
                                      "below gamma, so that climbing phi sooner is worth more than later")
    gae_lambda: float = setting(0.95, "GAE lambda")
    value_lr: float = setting(1e-3, "Adam's learning rate of the value heads")
    value_epochs: int = setting(5, "passes over the batch when fitting the values")
    value_minibatch: int = setting(2048, "samples per value-fit step")
    hidden: tuple[int, ...] = setting((64, 64), "hidden layer widths of every network (gate, options, values)")
    channels: int = setting(16, "convolution channels (--encoder cnn)")
    encoder: str | None = setting(None, "observation encoder (default: mlp for coords, keypoints for onehot and "
                                        "rgb); keypoints gives the MLP the positions of learned detectors "
                                        "(nets/keypoints.py); mlp on onehot flattens the planes; cnn reads "
                                        "them as an image", choices=("mlp", "cnn", "keypoints"))
    # the run
    num_envs: int = setting(64, "batched envs the in-process trainer steps")
    actors: int = setting(1, "groups the in-process trainer splits its envs into, each with its own sampler: "
                             "1 seeds it with --seed; N > 1 seeds them as the service seeds its actors "
                             "actor-0 .. actor-<N-1>, so that 2 with --num-envs 64 step the envs of the "
                             "deploy file's two actors")
    batch_steps: int = setting(4096, "env steps per update (num_envs x rollout length)")
    total_steps: int = setting(3_000_000, "the step budget: stop after this many")
    eval_every: int = setting(10, "updates between evaluations")
    eval_episodes: int = setting(256, "episodes per evaluation (one per env, all in one batch)")
    eval_greedy: bool = setting(False, "also evaluate the greedy policy (argmax of gate and options): greedy_*")
    checkpoint_every: int = setting(10, "updates between checkpoints (and at the end)")
    seed: int = setting(0, "seeds the model, the envs and every sampler")
    threads: int = setting(1, "torch threads (1: beside any busy process 2 collapse on libgomp's spin-waits)")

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
            if self.eigenoptions != "none":
                raise ValueError("eigenoptions need a gate to pick them: use algo=trhpo")
        if self.eigen_uses not in EIGEN_USES:
            raise ValueError(f"eigen_uses must be one of {', '.join(EIGEN_USES)}; got {self.eigen_uses!r}")
        if self.eigen_uses != "options" and self.eigenoptions == "none":
            raise ValueError(f"eigen_uses={self.eigen_uses} needs eigenfunctions: set eigenoptions to exact or learned")
        if self.eigen_uses != "options" and self.obs == "rgb":
            raise ValueError("eigen_uses=inputs/both reads the agent's and the goal's cell: use obs coords or onehot")
        if self.eigen_stop not in EIGEN_STOPS:
            raise ValueError(f"eigen_stop must be one of {', '.join(EIGEN_STOPS)}; got {self.eigen_stop!r}")
        if self.eigen_start not in EIGEN_STARTS:
            raise ValueError(f"eigen_start must be one of {', '.join(EIGEN_STARTS)}; got {self.eigen_start!r}")
        if self.eigen_start != "anywhere" and (not self.num_eigenoptions or self.obs == "rgb"):
            raise ValueError(f"eigen_start={self.eigen_start} closes eigenoptions on their peaks: it needs "
                             "eigenoptions (exact or learned, eigen_uses options or both) and coords or onehot "
                             "observations, which give the agent's cell")
        if self.eigen_view not in EIGEN_VIEWS:
            raise ValueError(f"eigen_view must be one of {', '.join(EIGEN_VIEWS)}; got {self.eigen_view!r}")
        if self.eigen_view != "full" and (not self.num_eigenoptions or self.obs == "rgb"):
            raise ValueError(f"eigen_view={self.eigen_view} masks the goal out of the eigenoptions' inputs: it "
                             "needs eigenoptions (exact or learned, eigen_uses options or both) and coords or "
                             "onehot observations, whose goal inputs stand apart")
        if self.eigen_calibration not in EIGEN_CALIBRATIONS:
            raise ValueError(f"eigen_calibration must be one of {', '.join(EIGEN_CALIBRATIONS)}; got "
                             f"{self.eigen_calibration!r}")
        if self.eigen_learning not in EIGEN_LEARNING:
            raise ValueError(f"eigen_learning must be one of {', '.join(EIGEN_LEARNING)}; got {self.eigen_learning!r}")
        if self.eigen_learning != "on" and not self.num_eigenoptions:
            raise ValueError(f"eigen_learning={self.eigen_learning} holds the eigenoptions still: it needs "
                             "eigenoptions (exact or learned, eigen_uses options or both)")
        if self.eigen_learning_after is not None and (self.eigen_learning_after not in EIGEN_LEARNING[1:]
                                                      or self.eigen_learning != "on" or not self.num_eigenoptions
                                                      or self.usage_task_below is None):
            raise ValueError(f"eigen_learning_after is what usage_task_below switches eigen_learning=on to: it "
                             f"must be off, with eigen_learning=on, eigenoptions and usage_task_below; got "
                             f"eigen_learning={self.eigen_learning!r}, eigen_learning_after="
                             f"{self.eigen_learning_after!r}, usage_task_below={self.usage_task_below!r}")
        if self.task_stop not in TASK_STOPS:
            raise ValueError(f"task_stop must be one of {', '.join(TASK_STOPS)}; got {self.task_stop!r}")
        if self.task_stop != "tau" and (self.algo != "trhpo" or self.options + self.num_eigenoptions < 2):
            raise ValueError(f"task_stop={self.task_stop} hands the state back to the gate: it needs algo=trhpo "
                             "and at least two options")
        if self.eigen_duration and not self.num_eigenoptions:
            raise ValueError(f"eigen_duration={self.eigen_duration} sets the eigenoptions' tau: set eigenoptions "
                             "to exact or learned and eigen_uses to options or both")
        if self.eigen_duration_after is not None and (self.eigen_stop_after is None and self.eigen_start_after is None):
            raise ValueError(f"eigen_duration_after={self.eigen_duration_after} is what the switch of "
                             "eigen_stop_after or eigen_start_after sets eigen_duration to: set one of them")
        if self.eigen_stop != "tau" and not self.num_eigenoptions:
            raise ValueError(f"eigen_stop={self.eigen_stop} ends eigenoptions: set eigenoptions to exact or learned "
                             "and eigen_uses to options or both")
        if self.eigen_directions and (self.eigen_directions < 2 or self.eigenfunctions < 2
                                      or self.eigenoptions == "none"):
            raise ValueError(f"eigen_directions={self.eigen_directions} turns the plane of phi_1 and phi_2: it "
                             "must be 0 or at least 2, with eigenoptions exact or learned and eigenfunctions >= 2")
        if self.eigen_rotation not in EIGEN_ROTATIONS:
            raise ValueError(f"eigen_rotation must be one of {', '.join(EIGEN_ROTATIONS)}; got "
                             f"{self.eigen_rotation!r}")
        if self.eigen_rotation != "none" and (self.eigenfunctions < 2 or self.eigenoptions == "none"):
            raise ValueError(f"eigen_rotation={self.eigen_rotation} turns the plane of phi_1 and phi_2: it needs "
                             "eigenoptions exact or learned and eigenfunctions >= 2")
        if self.shaping_weight and self.eigenoptions == "none":
            raise ValueError("shaping_weight needs eigenfunctions: set eigenoptions to exact or learned")
        if self.usage_over not in USAGE_OVER or self.usage_after not in USAGE_OVER[1:]:
            raise ValueError(f"usage_over must be one of {', '.join(USAGE_OVER)} and usage_after task or task-pull; "
                             f"got {self.usage_over!r}, {self.usage_after!r}")
        if self.mi_options not in MI_OPTIONS or self.mi_after not in MI_OPTIONS:
            raise ValueError(f"mi_options and mi_after must be all or task; got {self.mi_options!r}, "
                             f"{self.mi_after!r}")
        if self.mi_options != "all" and not self.num_eigenoptions:
            raise ValueError("mi_options=task leaves the eigenoptions out of the mutual information: it needs "
                             "eigenoptions (exact or learned, eigen_uses options or both)")
        if self.mi_after != "all" and (self.usage_task_below is None or self.mi_options != "all"):
            raise ValueError("mi_after is what usage_task_below switches mi_options to: it needs usage_task_below "
                             "and mi_options=all")
        for name, first, later in (("eigen_stop", "tau", "no-raise"), ("eigen_start", "anywhere", "climbing")):
            after = getattr(self, f"{name}_after")
            if after is not None and not self.num_eigenoptions:
                raise ValueError(f"{name}_after={after} acts on eigenoptions: set eigenoptions to exact or learned "
                                 "and eigen_uses to options or both")
            if after is not None and (after != later or getattr(self, name) != first or self.rules_below is None):
                raise ValueError(f"{name}_after is what usage_task_below (or eigen_rules_below) switches "
                                 f"{name}={first} to: it must be {later}, with {name}={first} and one of those; "
                                 f"got {name}={getattr(self, name)!r}, {name}_after={after!r}, usage_task_below="
                                 f"{self.usage_task_below!r}")
        if self.eigen_rules_below is not None:
            if self.eigen_stop_after is None and self.eigen_start_after is None:
                raise ValueError("eigen_rules_below is when eigen_stop_after and eigen_start_after come in: set one")
            if not (self.eigen_rules_below >= 1 and math.isfinite(self.eigen_rules_below)):
                raise ValueError("eigen_rules_below must be a finite steps/optimal ratio >= 1; "
                                 f"got {self.eigen_rules_below!r}")
        if self.eigen_start_after is not None and self.obs == "rgb":
            raise ValueError("eigen_start_after=climbing reads the agent's cell: use obs coords or onehot")
        if self.entropy_weight_after is not None and self.usage_task_below is None:
            raise ValueError("entropy_weight_after is what usage_task_below switches entropy_weight to: it needs "
                             "usage_task_below")
        if not 0 <= self.eigen_explore < 1:
            raise ValueError(f"eigen_explore must be a share of the envs in [0, 1); got {self.eigen_explore!r}")
        if self.eigen_entropy_weight_after is not None and self.usage_task_below is None:
            raise ValueError("eigen_entropy_weight_after is what usage_task_below switches eigen_entropy_weight "
                             "to: it needs usage_task_below")
        if self.gate_max_kl_after is not None and self.usage_task_below is None:
            raise ValueError("gate_max_kl_after is what usage_task_below switches gate_max_kl to: it needs "
                             "usage_task_below")
        if self.usage_task_below is not None:
            if not (self.usage_task_below >= 1 and math.isfinite(self.usage_task_below)):
                raise ValueError("usage_task_below must be a finite steps/optimal ratio >= 1; "
                                 f"got {self.usage_task_below!r}")
            if self.usage_over != "all" or not self.num_eigenoptions:
                raise ValueError("usage_task_below switches the usage term from all options to the task options: "
                                 "it needs usage_over=all and eigenoptions (exact or learned, eigen_uses options "
                                 "or both)")
        if self.spectral_weights is not None and self.eigenoptions != "learned":
            raise ValueError("spectral_weights is read by eigenoptions=learned only")
        checks = {
            "options": self.options >= 1, "option_duration": self.option_duration >= 1,
            "eigen_duration": self.eigen_duration >= 0,
            "eigen_duration_after": self.eigen_duration_after is None or self.eigen_duration_after >= 1,
            "mi_weight": self.mi_weight >= 0, "usage_weight": self.usage_weight >= 0,
            "entropy_weight": self.entropy_weight >= 0, "shaping_weight": self.shaping_weight >= 0,
            "entropy_weight_after": self.entropy_weight_after is None or self.entropy_weight_after >= 0,
            "eigen_entropy_weight": self.eigen_entropy_weight is None or self.eigen_entropy_weight >= 0,
            "eigen_entropy_weight_after": (self.eigen_entropy_weight_after is None
                                           or self.eigen_entropy_weight_after >= 0),
            "max_kl": self.max_kl > 0,
            "gate_max_kl": self.gate_max_kl is None or self.gate_max_kl > 0,
            "gate_max_kl_after": self.gate_max_kl_after is None or self.gate_max_kl_after > 0,
            "gamma": 0 < self.gamma <= 1, "eigen_gamma": self.eigen_gamma is None or 0 < self.eigen_gamma <= 1,
            "gae_lambda": 0 <= self.gae_lambda <= 1,
            "num_envs": self.num_envs >= 1, "actors": self.actors >= 1 and self.num_envs % self.actors == 0,
            "fisher_subsample": self.fisher_subsample >= 1,
            "threads": self.threads >= 1, "eval_every": self.eval_every >= 1,
            "checkpoint_every": self.checkpoint_every >= 1, "eigenfunctions": self.eigenfunctions >= 1,
            "cg_iters": self.cg_iters >= 1,
            "value_epochs": self.value_epochs >= 1, "value_minibatch": self.value_minibatch >= 1,
            "batch_steps": self.batch_steps >= self.num_envs and self.batch_steps % self.num_envs == 0,
            "total_steps": self.total_steps >= self.batch_steps, "eval_episodes": self.eval_episodes >= 1,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"invalid setting(s): {', '.join(f'{b}={getattr(self, b)!r}' for b in bad)}"
                             " (batch_steps must be a multiple of num_envs and <= total_steps; "
                             "num_envs a multiple of actors)")

    @property
    def rollout_length(self) -> int:
        return self.batch_steps // self.num_envs

    @property
    def world(self) -> WorldConfig:
        return WorldConfig(size=self.size, mode=self.mode, obs=self.obs, layout=self.layout, max_steps=self.max_steps,
                           train_max_steps=self.train_max_steps)

    @property
    def rules_below(self) -> float | None:
        """The steps/optimal ratio of the switch that brings eigen_stop_after and eigen_start_after in."""
        return self.usage_task_below if self.eigen_rules_below is None else self.eigen_rules_below

    @property
    def phi_columns(self) -> int:
        """Columns of the φ table the eigenoptions and inputs read: m, or D + m − 2 with eigen_directions D."""
        return self.eigenfunctions + (self.eigen_directions - 2 if self.eigen_directions else 0)

    @property
    def num_eigenoptions(self) -> int:
        """Two per column of φ with eigenoptions, else 0; they follow the task options in the gate's choice."""
        return 0 if self.eigenoptions == "none" or self.eigen_uses == "inputs" else 2 * self.phi_columns

    @property
    def eigen_inputs(self) -> int:
        """The columns of φ when the networks read φ of the agent's and the goal's cell, else 0."""
        return 0 if self.eigenoptions == "none" or self.eigen_uses == "options" else self.phi_columns

    @property
    def eigenoption_gamma(self) -> float:
        """The eigenoptions' discount: ``eigen_gamma``, or ``gamma`` for a run saved before it existed."""
        return self.gamma if self.eigen_gamma is None else self.eigen_gamma

    @property
    def eigenoption_entropy_weight(self) -> float:
        """The eigenoptions' β: ``eigen_entropy_weight``, or ``entropy_weight`` for a run saved before it."""
        return self.entropy_weight if self.eigen_entropy_weight is None else self.eigen_entropy_weight

    @property
    def delta_gate(self) -> float:
        return self.max_kl if self.gate_max_kl is None else self.gate_max_kl

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d
