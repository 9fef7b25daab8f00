"""The models whose weights travel on the wire: their specs, and weights to and from a module.

A :class:`~protocol.messages.ModelSpec` says which network to build (``arch``)
and with what shape, so a receiver can build the sender's network before it
loads the weights; the networks themselves are in :mod:`nets` (``nets.policy``
builds ``hierarchical`` specs, ``nets.spectral`` builds ``spectral`` ones).
Importing this module does not import torch.

``hierarchical`` is the policy of TRHPO (and, with one option, of TRPO): a
gate over k options, k option policies and the values. ``spectral`` is the
spectral worker's eigenfunction network together with its Cholesky output
layer, whose factor is part of the published state: Y = [1, F_θ(x)] C⁻ᵀ.

Encoders (the spec's ``encoder``): an MLP over ``coords`` (scaled to [0, 1])
or flattened ``onehot`` planes, a small CNN over ``rgb`` frames or the two
``onehot`` planes, or ``keypoints`` over either (nets/keypoints.py: learned
detectors whose positions, as coordinates, are the MLP's input).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .messages import ModelSpec, Weights

if TYPE_CHECKING:
    from torch import nn

NUM_ACTIONS = 4
ENCODERS = ("mlp", "cnn", "keypoints")


def default_encoder(obs: str) -> str:
    """The encoder a new spec gets: keypoints for onehot and rgb, with which TRHPO meets the n=16
    target where the MLP over flattened planes does not and the CNN learns far slower (docs/results.md,
    "The policy's encoders")."""
    return "mlp" if obs == "coords" else "keypoints"


def legacy_encoder(obs: str) -> str:
    """The encoder of a spec written before specs named theirs: what it was built with then."""
    return "cnn" if obs == "rgb" else "mlp"


EIGEN_STOPS = ("tau", "no-raise")  # when an eigenoption ends (learner/eigenoptions.py)
EIGEN_STARTS = ("anywhere", "climbing")  # where the gate may start one (learner/eigenoptions.py)
TASK_STOPS = ("tau", "bump")  # when a task option ends (learner/eigenoptions.py)
EIGEN_VIEWS = ("full", "agent")  # what an eigenoption's policy reads (learner/eigenoptions.py)


def policy_spec(obs: str, obs_shape, size: int, options: int = 4, hidden=(64, 64), channels: int = 16,
                encoder: str | None = None, option_duration: int | None = None, eigenoptions: int = 0,
                eigen_inputs: int = 0, eigen_stop: str = "tau", eigen_start: str = "anywhere",
                task_stop: str = "tau", eigen_duration: int | None = None,
                eigen_duration_after: int | None = None, eigen_view: str = "full",
                eigen_explore: float = 0.0) -> ModelSpec:
    """``encoder``: mlp (coords, onehot), cnn or keypoints (rgb, onehot); default by ``obs``
    (``default_encoder``). ``option_duration``: the gate's τ, which the actors act with; it travels
    in the spec so that they cannot act with another than the learner's. ``eigen_stop``: when an
    eigenoption ends, ``tau`` (at the next decision, like a task option) or ``no-raise`` (also after its
    first step that does not raise its φ; the actors then need the φ table, which the weights carry).
    ``eigen_start``: where the gate may choose an eigenoption, ``anywhere`` or ``climbing`` (only in
    cells where one of its steps raises its φ; the weights carry the table of those cells). ``task_stop``:
    when a task option ends, ``tau`` or ``bump`` (also after a step that leaves the agent in its cell).
    ``eigen_duration``: τ_e, the steps an eigenoption runs before the gate decides again (None: τ, as the
    task options). ``eigen_duration_after``: the τ_e once the rules of eigen_stop or eigen_start are in
    force (the model's ``rules_in_force``), where a run brings them in later. ``eigen_view``: what an
    eigenoption's policy reads, ``full`` (the whole observation, as a task option) or ``agent`` (the agent's
    part alone: the goal's inputs are masked out of its networks). ``eigen_explore``: the share of each
    actor's envs (its last ones) where an eigenoption drawn uniformly stands in for the gate's choice, so
    that every eigenoption keeps acting in every cell (learner/eigenoptions.py)."""
    params = {"obs": obs, "obs_shape": [int(d) for d in obs_shape], "size": int(size), "options": int(options),
              "actions": NUM_ACTIONS, "hidden": [int(h) for h in hidden], "channels": int(channels),
              "encoder": encoder or default_encoder(obs)}
    if option_duration is not None:
        params["option_duration"] = int(option_duration)
    if eigenoptions:  # the last of the options; the gate keeps them closed until they have their φ
        params["eigenoptions"] = int(eigenoptions)
    if eigen_inputs:  # m: the networks also read φ_1..φ_m of the agent's and the goal's cell
        params["eigen_inputs"] = int(eigen_inputs)
    if eigen_stop not in EIGEN_STOPS:
        raise ValueError(f"eigen_stop must be one of {', '.join(EIGEN_STOPS)}; got {eigen_stop!r}")
    if eigen_stop != "tau":  # left out at the default: specs saved before it mean tau
        if not eigenoptions:
            raise ValueError(f"eigen_stop={eigen_stop} needs eigenoptions")
        params["eigen_stop"] = eigen_stop
    if eigen_start not in EIGEN_STARTS:
        raise ValueError(f"eigen_start must be one of {', '.join(EIGEN_STARTS)}; got {eigen_start!r}")
    if eigen_start != "anywhere":  # left out at the default, as eigen_stop
        if not eigenoptions:
            raise ValueError(f"eigen_start={eigen_start} needs eigenoptions")
        if obs == "rgb":
            raise ValueError("eigen_start=climbing reads the agent's cell from coords or onehot observations, not rgb")
        params["eigen_start"] = eigen_start
    if eigen_duration is not None:  # left out when unset: specs saved before it mean τ
        if not eigenoptions:
            raise ValueError(f"eigen_duration={eigen_duration} sets the eigenoptions' τ: it needs eigenoptions")
        if int(eigen_duration) < 1:
            raise ValueError(f"eigen_duration must be >= 1 steps; got {eigen_duration!r}")
        params["eigen_duration"] = int(eigen_duration)
    if eigen_duration_after is not None:
        if eigen_stop == "tau" and eigen_start == "anywhere":
            raise ValueError(f"eigen_duration_after={eigen_duration_after} acts once the eigen_stop or eigen_start "
                             "rules are in force: set one of them")
        if int(eigen_duration_after) < 1:
            raise ValueError(f"eigen_duration_after must be >= 1 steps; got {eigen_duration_after!r}")
        params["eigen_duration_after"] = int(eigen_duration_after)
    if eigen_view not in EIGEN_VIEWS:
        raise ValueError(f"eigen_view must be one of {', '.join(EIGEN_VIEWS)}; got {eigen_view!r}")
    if eigen_view != "full":  # left out at the default, as eigen_stop
        if not eigenoptions:
            raise ValueError(f"eigen_view={eigen_view} masks the goal out of the eigenoptions: it needs eigenoptions")
        if obs == "rgb":
            raise ValueError("eigen_view=agent masks the goal's inputs, which an rgb frame does not keep apart: "
                             "use coords or onehot")
        params["eigen_view"] = eigen_view
    if eigen_explore:  # left out at 0, as eigen_stop
        if not eigenoptions:
            raise ValueError(f"eigen_explore={eigen_explore} draws eigenoptions in some envs: it needs eigenoptions")
        if not 0 < float(eigen_explore) < 1:
            raise ValueError(f"eigen_explore must be a share of the envs in [0, 1); got {eigen_explore!r}")
        params["eigen_explore"] = float(eigen_explore)
    if task_stop not in TASK_STOPS:
        raise ValueError(f"task_stop must be one of {', '.join(TASK_STOPS)}; got {task_stop!r}")
    if task_stop != "tau":  # left out at the default, as eigen_stop
        if options < 2:
            raise ValueError(f"task_stop={task_stop} hands the state back to a gate: it needs options >= 2")
        params["task_stop"] = task_stop
    return ModelSpec(arch="hierarchical", params=params)


def check_encoder(obs: str, encoder: str) -> None:
    """ValueError unless ``encoder`` can read ``obs``: coords are not an image, rgb is not flattened."""
    allowed = {"coords": ("mlp",), "onehot": ENCODERS, "rgb": ("cnn", "keypoints")}.get(obs, ())
    if encoder not in allowed:
        raise ValueError(f"encoder {encoder!r} cannot read {obs!r} observations; use {' or '.join(allowed) or '-'}")


def spectral_spec(obs: str, obs_shape, size: int, k: int, hidden=(256, 256, 256), channels: int = 16,
                  whiten: bool = True, encoder: str = "flatten") -> ModelSpec:
    """``whiten``: whether outputs go through the Cholesky layer (False for methods that do not use it);
    ``encoder``: the rgb CNN's head, flatten or keypoints (ignored for other observations)."""
    return ModelSpec(arch="spectral", params={
        "obs": obs, "obs_shape": [int(d) for d in obs_shape], "size": int(size), "k": int(k),
        "hidden": [int(h) for h in hidden], "channels": int(channels), "whiten": bool(whiten),
        "encoder": str(encoder)})


def to_weights(model: nn.Module, spec: ModelSpec, version: int) -> Weights:
    """The model's parameters as a Weights message (float32 arrays)."""
    tensors = {name.replace("/", "."): t.detach().cpu().numpy().astype(np.float32, copy=True)
               for name, t in model.state_dict().items()}
    return Weights(version=version, model=spec, tensors=tensors)


def load_weights(model: nn.Module, weights: Weights) -> None:
    """Load a Weights message, refusing tensors that do not fit the model."""
    import torch  # here: the specs above need no torch, and only loading needs it

    state = model.state_dict()
    if set(weights.tensors) != set(state):
        missing, extra = set(state) - set(weights.tensors), set(weights.tensors) - set(state)
        raise ValueError(f"weights do not fit the model: missing {sorted(missing)}, unexpected {sorted(extra)}")
    for name, arr in weights.tensors.items():
        if tuple(arr.shape) != tuple(state[name].shape):
            raise ValueError(f"weights {name!r}: shape {arr.shape} does not fit {tuple(state[name].shape)}")
    model.load_state_dict({k: torch.from_numpy(np.array(v, dtype=np.float32)) for k, v in weights.tensors.items()})
