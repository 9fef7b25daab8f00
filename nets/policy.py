"""The hierarchical policy, built from a ``hierarchical`` ModelSpec (protocol.models).

``hierarchical`` is the policy of TRHPO (and, with one option, of TRPO):

- a gate π_g(o | s): one network with k logits;
- k option policies π(a | s, o): k networks of the same shape, held as one
  *ensemble* whose parameters have a leading member axis, so all options run
  in one batched call and a trust-region step can update exactly one member;
- values: one network with k + 1 outputs, V_g(s) then V(s, o) for each o.

Encoders (the spec's ``encoder``): an MLP over ``coords`` (scaled to [0, 1])
or flattened ``onehot`` planes, a small CNN over ``rgb`` frames (grouped
convolutions, one group per member), or the same CNN over the two ``onehot``
planes (agent, goal) as a 2-channel image, or ``keypoints`` over either
(nets/keypoints.py: learned detectors whose positions, as coordinates,
are the MLP's input; one encoder per member). Hidden layers use tanh, as
TRPO's reference networks do.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from protocol.messages import ModelSpec
from protocol.models import EIGEN_VIEWS, TASK_STOPS, check_encoder, legacy_encoder

from .keypoints import KEYPOINTS, AxisSoftArgmax, profiles

# The keypoints encoders' standardisation rate (nets/keypoints.py), per update: without it TRHPO
# on n=16 rgb peaked early and then lost its success, as the unscaled positions barely moved with
# the agent (docs/results.md, "The policy's encoders").
KEYPOINT_RATE = 0.05


class EnsembleLinear(nn.Module):
    """m independent linear layers: (B, m, in) → (B, m, out)."""

    def __init__(self, members: int, d_in: int, d_out: int, gain: float = 1.0):
        super().__init__()
        w = torch.empty(members, d_in, d_out)
        for i in range(members):
            nn.init.orthogonal_(w[i].T, gain=gain)
        self.weight = nn.Parameter(w)
        self.bias = nn.Parameter(torch.zeros(members, d_out))
        self.register_buffer("mask", None, persistent=False)  # (m, in, 1) or None: ``blind``

    def blind(self, members, rows) -> None:
        """Members ``members`` no longer read inputs ``rows``: their weights there are 0 and stay 0 (a
        mask, not a buffer of the state: the spec rebuilds it, and its gradient there is 0)."""
        mask = torch.ones(self.weight.shape[:2] + (1,))
        mask[np.ix_(list(members), list(rows))] = 0.0
        with torch.no_grad():
            self.weight.mul_(mask)
        self.mask = mask

    def _weight(self, member: int | None = None) -> torch.Tensor:
        if member is None:
            return self.weight if self.mask is None else self.weight * self.mask
        return self.weight[member] if self.mask is None else self.weight[member] * self.mask[member]

    def forward(self, x: torch.Tensor, member: int | None = None) -> torch.Tensor:
        """x: (B, m, in), or (B, in) shared by all members, or (B, in) for ``member``."""
        if member is not None:
            return x @ self._weight(member) + self.bias[member]
        m, d_in, d_out = self.weight.shape
        if x.dim() == 2:  # one input for every member: a single matrix product
            w = self._weight().permute(1, 0, 2).reshape(d_in, m * d_out)
            return (x @ w).view(-1, m, d_out) + self.bias
        return torch.bmm(x.transpose(0, 1), self._weight()).transpose(0, 1) + self.bias


class EnsembleNet(nn.Module):
    """m networks of one shape over the same observations.

    ``forward(x)`` gives (B, m, out); ``forward(x, member=j)`` runs member j
    alone, (B, out). ``member_slices(j)`` names member j's parameters.
    """

    def __init__(self, spec: dict, members: int, d_out: int, out_gain: float, extra: int = 0,
                 blind: tuple[int, ...] = ()):
        """``extra``: features the caller appends to the encoder's, the agent's half then the goal's;
        ``blind``: members that read none of the goal's inputs (:meth:`blind_goal`)."""
        super().__init__()
        self.members = members
        encoder = spec.get("encoder", legacy_encoder(spec["obs"]))
        self.conv = encoder == "cnn"
        hidden = list(spec["hidden"])
        planes = 3 if spec["obs"] == "rgb" else 2  # rgb channels, or onehot's agent and goal planes
        self.keypoints = None
        self.register_buffer("conv_mask", None, persistent=False)  # (c m, planes, 3, 3) or None: ``blind_goal``
        if encoder == "keypoints":
            n = spec["size"]
            self.keypoints = nn.ModuleList(AxisSoftArgmax(KEYPOINTS, n, n, planes, rate=KEYPOINT_RATE)
                                           for _ in range(members))
            d_in = 2 * KEYPOINTS
        elif self.conv:
            c, n = spec["channels"], spec["size"]
            self.conv1 = nn.Conv2d(planes * members, c * members, 3, padding=1, groups=members)
            self.conv2 = nn.Conv2d(c * members, c * members, 3, stride=2, padding=1, groups=members)
            d_in = c * math.ceil(n / 2) ** 2
        else:
            d_in = int(np.prod(spec["obs_shape"]))
        dims = [d_in + extra, *hidden]  # extra: features the caller appends to the encoder's (forward's extra)
        self.hidden = nn.ModuleList(EnsembleLinear(members, a, b, gain=math.sqrt(2)) for a, b in zip(dims, dims[1:]))
        self.out = EnsembleLinear(members, dims[-1], d_out, gain=out_gain)
        if blind:
            self.blind_goal(spec, blind, d_in, extra)

    def blind_goal(self, spec: dict, members: tuple[int, ...], d_in: int, extra: int) -> None:
        """Mask the goal's inputs out of ``members``: the goal's coordinates (coords) or plane (onehot: the
        MLP's flattened rows, the keypoints' detectors, the CNN's first filters), and the goal's half of
        ``extra``. An rgb frame draws the goal among the walls, with no input of its own to mask."""
        if spec["obs"] == "rgb":
            raise ValueError("a goal-blind member needs coords or onehot observations, not rgb")
        rows = list(range(d_in + extra // 2, d_in + extra))
        if self.keypoints is not None:
            for j in members:
                self.keypoints[j].blind_planes([1])
        elif self.conv:
            c = self.conv1.out_channels // self.members
            mask = torch.ones_like(self.conv1.weight)
            for j in members:
                mask[j * c:(j + 1) * c, 1] = 0.0
            with torch.no_grad():
                self.conv1.weight.mul_(mask)
            self.conv_mask = mask
        elif spec["obs"] == "coords":
            rows += list(range(2, d_in))
        else:  # onehot planes, flattened: the agent's n² rows, then the goal's
            rows += list(range(d_in // 2, d_in))
        if rows:
            self.hidden[0].blind(members, rows)

    def calibrate(self, x: torch.Tensor, pairs: torch.Tensor | None = None, hold: tuple[int, ...] = ()) -> None:
        """The keypoints encoders' centre (from the first batch) and running statistics; a no-op for other encoders.
        ``pairs``: the one-hot planes' coordinate pairs, for the keypoints encoders (nets/keypoints.py).
        ``hold``: members whose statistics stay as the first batch set them."""
        for j, enc in enumerate(self.keypoints or ()):
            if j not in hold or not enc.calibrated.item():
                enc.calibrate(x, pairs)

    def _features(self, x: torch.Tensor, member: int | None, pairs: torch.Tensor | None) -> torch.Tensor:
        b = x.shape[0]
        if self.keypoints is not None:
            if member is not None:
                return self.keypoints[member](x, pairs)
            return torch.stack([enc(x, pairs) for enc in self.keypoints], dim=1)
        if not self.conv:
            return x.reshape(b, -1)
        m = self.members
        w1 = self.conv1.weight if self.conv_mask is None else self.conv1.weight * self.conv_mask
        if member is None:
            h = torch.relu(nn.functional.conv2d(x.repeat(1, m, 1, 1), w1, self.conv1.bias, padding=1, groups=m))
            h = torch.relu(self.conv2(h))
            return h.reshape(b, m, -1)
        c = self.conv1.out_channels // m
        sl = slice(member * c, (member + 1) * c)
        h = torch.relu(nn.functional.conv2d(x, w1[sl], self.conv1.bias[sl], padding=1))
        h = torch.relu(nn.functional.conv2d(h, self.conv2.weight[sl], self.conv2.bias[sl], stride=2, padding=1))
        return h.reshape(b, -1)

    def forward(self, x: torch.Tensor, member: int | None = None, extra: torch.Tensor | None = None,
                pairs: torch.Tensor | None = None) -> torch.Tensor:
        """``extra`` (B, e): features appended to every member's encoder output (the policy's cell features);
        ``pairs``: as in ``calibrate``."""
        h = self._features(x, member, pairs)
        if extra is not None:
            h = torch.cat([h, extra if h.dim() == 2 else extra[:, None].expand(-1, h.shape[1], -1)], dim=-1)
        for layer in self.hidden:
            h = torch.tanh(layer(h, member))
        return self.out(h, member)

    def member_parameters(self, member: int) -> list[tuple[nn.Parameter, int | slice]]:
        """(parameter, index) pairs such that ``parameter[index]`` is member ``member``'s part."""
        out: list[tuple[nn.Parameter, int | slice]] = []
        if self.keypoints is not None:
            out += [(p, slice(None)) for p in self.keypoints[member].parameters()]
        if self.conv:
            for conv in (self.conv1, self.conv2):
                c = conv.out_channels // self.members
                sl = slice(member * c, (member + 1) * c)
                out += [(conv.weight, sl), (conv.bias, sl)]
        for layer in [*self.hidden, self.out]:
            out += [(layer.weight, member), (layer.bias, member)]
        return out


CLOSED_LOGIT = 1e4  # subtracted from a closed option's gate logit: exp underflows to exactly 0 in float32


class HierarchicalPolicy(nn.Module):
    """Gate, k options and values over one kind of observation (see module doc)."""

    def __init__(self, spec: ModelSpec):
        super().__init__()
        if spec.arch != "hierarchical":
            raise ValueError(f"model arch {spec.arch!r} is not 'hierarchical'")
        p = spec.params
        missing = {"obs", "obs_shape", "size", "options", "actions", "hidden", "channels"} - p.keys()
        if missing:
            raise ValueError(f"model spec is missing {', '.join(sorted(missing))}")
        if p["obs"] not in ("coords", "onehot", "rgb"):
            raise ValueError(f"model spec obs {p['obs']!r} must be coords, onehot or rgb")
        self.encoder = p.get("encoder", legacy_encoder(p["obs"]))
        check_encoder(p["obs"], self.encoder)
        self.spec = spec
        self.k, self.obs_kind, self.size = int(p["options"]), p["obs"], int(p["size"])
        self.eigen_inputs = int(p.get("eigen_inputs", 0))  # m: φ_1..φ_m of the agent's and the goal's cell
        if self.eigen_inputs and self.obs_kind == "rgb":
            raise ValueError("eigen_inputs read the agent's and the goal's cell from coords or onehot observations, "
                             "not rgb")
        extra = 2 * self.eigen_inputs
        self.gate = EnsembleNet(p, 1, self.k, out_gain=0.01, extra=extra)
        self.eigenoptions = int(p.get("eigenoptions", 0))  # the last of the k options (learner/eigenoptions.py)
        self.eigen_view = p.get("eigen_view", "full")  # what an eigenoption's policy reads
        if self.eigen_view not in EIGEN_VIEWS or (self.eigen_view != "full" and not self.eigenoptions):
            raise ValueError(f"eigen_view {self.eigen_view!r} must be full, or agent with eigenoptions")
        # agent: the eigenoptions' purpose, the change of φ of the agent's cell, does not depend on the goal
        blind = tuple(range(self.k - self.eigenoptions, self.k)) if self.eigen_view == "agent" else ()
        self.options = EnsembleNet(p, self.k, int(p["actions"]), out_gain=0.01, extra=extra, blind=blind)
        self.values = EnsembleNet(p, 1, self.k + 1, out_gain=1.0, extra=extra)
        if self.eigen_inputs:
            # (n*n, m) φ at every flat cell, from the learner (exact, or the spectral worker's); a buffer, so
            # it travels with the weights to the actors. Zeros until the learner has a φ.
            self.register_buffer("phi_inputs", torch.zeros(self.size ** 2, self.eigen_inputs))
        # keypoints over onehot planes compute their positions per coordinate pair (nets/keypoints.py); False
        # forces the direct path, the same function, for bench/keypoint_pairs.py's baseline and the tests
        self.keypoint_pairs = True
        if self.eigenoptions:
            # 1 where the gate may not choose: eigenoptions stay closed until the learner has their φ. A
            # buffer, so the actors' copies of the gate close and open with the learner's.
            self.register_buffer("closed", torch.zeros(self.k))
        self.eigen_stop = p.get("eigen_stop", "tau")  # when an eigenoption ends (learner/eigenoptions.py)
        if self.eigen_stop != "tau":
            if self.eigen_stop != "no-raise" or not self.eigenoptions:
                raise ValueError(f"eigen_stop {self.eigen_stop!r} must be tau, or no-raise with eigenoptions")
            # (n*n, m) the eigenoptions' φ, from the learner: the actors end an eigenoption by it
            self.register_buffer("phi_options", torch.zeros(self.size ** 2, self.eigenoptions // 2))
        self.eigen_start = p.get("eigen_start", "anywhere")  # where the gate may start one (learner/eigenoptions.py)
        if self.eigen_start != "anywhere":
            if self.eigen_start != "climbing" or not self.eigenoptions or self.obs_kind == "rgb":
                raise ValueError(f"eigen_start {self.eigen_start!r} must be anywhere, or climbing with eigenoptions "
                                 "over coords or onehot")
            # (n*n, 2m) 1 where an eigenoption has nothing to climb (a peak of its signed φ), from the learner:
            # the gate may not start it there. Zeros (open everywhere) until the learner has a φ.
            self.register_buffer("peak_cells", torch.zeros(self.size ** 2, self.eigenoptions))
        if self.eigen_stop != "tau" or self.eigen_start != "anywhere":
            # (2,) 1 where the rule of eigen_stop, then of eigen_start, is in force, from the learner: a run may
            # bring them in later (learner/config.py, eigen_stop_after), and until then acts as tau and anywhere
            self.register_buffer("rules_in_force", torch.ones(2))
        self.task_stop = p.get("task_stop", "tau")  # when a task option ends (learner/eigenoptions.py)
        if self.task_stop not in TASK_STOPS or (self.task_stop != "tau" and self.k < 2):
            raise ValueError(f"task_stop {self.task_stop!r} must be tau, or bump with a gate over options")
        self.eigen_duration = int(p.get("eigen_duration", 0))  # τ_e of the eigenoptions; 0: the gate's τ
        if self.eigen_duration and (self.eigen_duration < 1 or not self.eigenoptions):
            raise ValueError(f"eigen_duration {self.eigen_duration!r} must be >= 1, with eigenoptions")
        self.eigen_duration_after = int(p.get("eigen_duration_after", 0))  # τ_e under the rules; 0: unchanged
        if self.eigen_duration_after and not hasattr(self, "rules_in_force"):
            raise ValueError("eigen_duration_after acts under the eigen_stop or eigen_start rules: set one")
        self.eigen_explore = float(p.get("eigen_explore", 0.0))  # share of the envs that draw eigenoptions
        if self.eigen_explore and not (self.eigenoptions and 0 < self.eigen_explore < 1):
            raise ValueError(f"eigen_explore {self.eigen_explore!r} must be a share in [0, 1), with eigenoptions")
        # whether the actors must check each step for an option's early end (``stalled_cells``)
        self.ends_early = self.eigen_stop != "tau" or self.task_stop != "tau"
        self._needs_cells = bool(self.eigen_inputs) or self.eigen_start != "anywhere"

    def explore_envs(self, num_envs: int) -> np.ndarray:
        """(num_envs,) bool: the envs of an actor's batch where the eigenoptions are drawn uniformly instead of
        by the gate (the spec's eigen_explore share, rounded, of the last envs); the learner leaves their steps
        out of everything but the eigenoptions' own steps and values."""
        out = np.zeros(num_envs, dtype=bool)
        out[num_envs - int(np.floor(self.eigen_explore * num_envs + 0.5)):] = True
        return out

    def explore_logp(self, gate: torch.Tensor) -> torch.Tensor:
        """(B, k) log-probabilities uniform over the eigenoptions the gate may choose in each row (those
        ``gate``, the gate's log-probabilities, does not close: a closed option's log-probability is about
        -CLOSED_LOGIT, finite, and its probability exactly 0); a row where it may choose none keeps the gate's."""
        eigen = torch.zeros(self.k, dtype=torch.bool)
        eigen[self.k - self.eigenoptions:] = True
        allowed = eigen & (gate.exp() > 0)
        uniform = torch.log_softmax(torch.zeros_like(gate).masked_fill(~allowed, float("-inf")), dim=-1)
        return torch.where(allowed.any(-1, keepdim=True), uniform, gate)

    def option_limits(self, tau: int) -> np.ndarray:
        """(k,) int64: the steps each option runs before the gate decides again, unless it stalls first:
        the gate's τ, and for the eigenoptions the spec's eigen_duration τ_e where it sets one, or its
        eigen_duration_after once the rules are in force (``rules_in_force``, which the weights carry)."""
        limits = np.full(self.k, int(tau), dtype=np.int64)
        tau_e = self.eigen_duration
        if self.eigen_duration_after and bool(self.rules_in_force.min()):
            tau_e = self.eigen_duration_after
        if tau_e:
            limits[self.k - self.eigenoptions:] = tau_e
        return limits

    def close_eigenoptions(self, closed: bool = True) -> None:
        self.closed[self.k - self.eigenoptions:] = float(closed)

    @property
    def open_options(self) -> torch.Tensor:
        """(k,) bool: the options the gate may choose."""
        if not self.eigenoptions:
            return torch.ones(self.k, dtype=torch.bool)
        return self.closed == 0

    def preprocess(self, obs) -> torch.Tensor:
        """Raw observations (B, *obs_shape) as the float input of the networks."""
        x = torch.as_tensor(np.asarray(obs))
        if self.obs_kind == "coords":
            return x.float() / (self.size - 1)
        if self.encoder == "keypoints":  # row and column profiles of the planes or the frame (nets/keypoints.py)
            return profiles(x.permute(0, 2, 3, 1).float() if self.obs_kind == "onehot" else x.float() / 255.0)
        if self.obs_kind == "onehot":  # (B, 2, n, n) planes: the MLP flattens them, the CNN reads them as images
            return x.float()
        return x.permute(0, 3, 1, 2).float() / 255.0

    def calibrate(self, x: torch.Tensor, hold_eigenoptions: bool = False) -> None:
        """Data-dependent initialisation from a preprocessed batch: the keypoints encoders' statistics.
        ``hold_eigenoptions``: the eigenoptions' encoders keep the statistics of the first batch."""
        _, pairs = self._layout(x)
        hold = tuple(range(self.k - self.eigenoptions, self.k)) if hold_eigenoptions else ()
        self.gate.calibrate(x, pairs)
        self.options.calibrate(x, pairs, hold)
        self.values.calibrate(x, pairs)

    def set_phi_inputs(self, table: np.ndarray) -> None:
        """φ (n*n, m) at every flat cell, as the networks' cell features."""
        self.phi_inputs.copy_(torch.as_tensor(np.asarray(table), dtype=torch.float32))

    def set_phi_options(self, table: np.ndarray) -> None:
        """φ (n*n, m) of the eigenoptions, which ``stalled_cells`` reads (eigen_stop no-raise)."""
        self.phi_options.copy_(torch.as_tensor(np.asarray(table), dtype=torch.float32))

    def set_rules_in_force(self, stop: bool, start: bool) -> None:
        """Whether eigen_stop's and eigen_start's rules act (both do unless a learner holds them back)."""
        self.rules_in_force.copy_(torch.tensor([float(stop), float(start)]))

    @property
    def stop_rule_in_force(self) -> bool:
        return self.eigen_stop != "tau" and bool(self.rules_in_force[0])

    @property
    def start_rule_in_force(self) -> bool:
        return self.eigen_start != "anywhere" and bool(self.rules_in_force[1])

    def set_peak_cells(self, peaks: np.ndarray) -> None:
        """(n*n, 2m) bool, where each eigenoption has nothing to climb (``learner.eigenoptions.peaks``)."""
        self.peak_cells.copy_(torch.as_tensor(np.asarray(peaks), dtype=torch.float32))

    def stalled_cells(self, cells: np.ndarray, next_cells: np.ndarray, options: np.ndarray) -> np.ndarray:
        """(B,) bool: where the active option (``options`` (B,)) ends after its step from the agent's flat
        cell ``cells`` to ``next_cells`` (the actors and the tabulated evaluation). With eigen_stop no-raise
        in force, an eigenoption whose step did not raise its signed φ by more than 1e-6 of φ's largest value: a bump
        into a wall, a step down, or a step on a plateau. With task_stop bump, a task option whose step left
        the agent in its cell. False everywhere with both at tau."""
        options = np.asarray(options)
        stalled = np.zeros(options.shape, dtype=bool)
        if self.task_stop == "bump":
            stalled |= (options < self.k - self.eigenoptions) & (np.asarray(next_cells) == np.asarray(cells))
        if not self.stop_rule_in_force:
            return stalled
        table = self.phi_options.double().numpy()
        m = table.shape[1]
        column = options - (self.k - self.eigenoptions)  # +φ_1..+φ_m, then −φ_1..−φ_m
        eigen = column >= 0
        col = np.where(eigen, column, 0)
        sign = np.where(col < m, 1.0, -1.0)
        rise = sign * (table[next_cells, col % m] - table[cells, col % m])
        return stalled | (eigen & (rise <= 1e-6 * max(float(np.abs(table).max()), 1e-12)))

    def _layout(self, x: torch.Tensor) -> tuple[tuple[torch.Tensor, torch.Tensor] | None, torch.Tensor | None]:
        """The agent's and the goal's flat cells (B,) in a preprocessed batch, where eigen_inputs or
        eigen_start need them,
        and, for keypoints over onehot planes, the planes' coordinate pairs (nets/keypoints.py), or None.

        Batches of at most n² rows, and profiles that are not exactly those of two one-hot planes, take the
        keypoints' direct path."""
        n = self.size
        if self.encoder == "keypoints" and self.obs_kind == "onehot":  # (B, W + H, planes): columns, then rows
            # below n² rows the pairs' table costs more than the direct path: an actor's step, say
            want_pairs = self.keypoint_pairs and x.shape[0] > n * n
            if not (want_pairs or self._needs_cells):
                return None, None
            axes = x.reshape(x.shape[0], 2, n, 2)  # (B, axis, coordinate, plane)
            top, at = axes.max(dim=2)  # (B, axis, plane)
            onehot = (want_pairs and bool((top == 1).all()) and bool((axes.sum(2) == 1).all())
                      and bool((x >= 0).all()))
            flat = at[:, 1] * n + at[:, 0]  # rows · n + columns: (B, plane)
            cells = (flat[:, 0], flat[:, 1]) if self._needs_cells else None
            return cells, at[..., 0] * n + at[..., 1] if onehot else None  # per axis: agent's · n + goal's
        if not self._needs_cells:
            return None, None
        if self.obs_kind == "coords":  # scaled to [0, 1] by preprocess
            rc = (x[:, :4] * (n - 1)).round().long()
            return (rc[:, 0] * n + rc[:, 1], rc[:, 2] * n + rc[:, 3]), None
        planes = x.reshape(x.shape[0], 2, -1).argmax(2)  # (B, 2, n, n) planes
        return (planes[:, 0], planes[:, 1]), None

    def _inputs(self, x: torch.Tensor, layout=None) -> dict:
        """The networks' keyword inputs beside x: ``extra``, (B, 2m) φ of the agent's cell, then of the
        goal's (eigen_inputs), and the keypoints' ``pairs``; ``layout``: ``_layout(x)``, where known."""
        cells, pairs = layout or self._layout(x)
        extra = (torch.cat([self.phi_inputs[cells[0]], self.phi_inputs[cells[1]]], dim=1)
                 if self.eigen_inputs else None)
        return {"extra": extra, "pairs": pairs}

    def gate_logp(self, x: torch.Tensor) -> torch.Tensor:
        """(B, k) log π_g(o | s); a closed option's probability is 0 (its log about -1e4, so p log p stays 0).
        With eigen_start climbing in force an eigenoption is also closed in the cells where it has nothing to
        climb."""
        layout = self._layout(x)
        logits = self.gate(x, **self._inputs(x, layout))[:, 0]
        if self.eigenoptions:
            logits = logits - CLOSED_LOGIT * self.closed
        if self.start_rule_in_force:  # the task options' columns are never closed by a cell
            peaks = torch.nn.functional.pad(self.peak_cells[layout[0][0]], (self.k - self.eigenoptions, 0))
            logits = logits - CLOSED_LOGIT * peaks
        return torch.log_softmax(logits, dim=-1)

    def option_logp(self, x: torch.Tensor, option: int | None = None) -> torch.Tensor:
        """(B, k, A) log π(a | s, o) for all options, or (B, A) for one."""
        return torch.log_softmax(self.options(x, option, **self._inputs(x)), dim=-1)

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """(B, k + 1): V_g(s), then V(s, o) for o = 0..k-1."""
        return self.values(x, **self._inputs(x))[:, 0]


def build_model(spec: ModelSpec) -> HierarchicalPolicy:
    return HierarchicalPolicy(spec)
