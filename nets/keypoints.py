"""Keypoints: where learned colour detectors fire in an image, as coordinates.

The encoder that both the policy and the spectral network can put in front of
their MLP for image-like observations (rgb frames, onehot planes). A detector
is a 1×1 convolution: a linear map of one pixel's channels. Its response map
goes through a soft-argmax along each axis, over the map summed across the
other axis, so a detector that fires on one object (the agent's colour, the
agent's plane) reports that object's column and row in [-1, 1]. The MLP
behind it then sees coordinates, in which neighbouring cells are neighbours,
rather than a flattened image in which two neighbouring states share almost
nothing.

Because a detector is linear, summing its responses along a row equals
applying it to the row's summed channels. ``profiles`` therefore reduces an
image to its W column sums and H row sums once, in preprocessing, and every
forward pass costs that of (W + H) × P numbers instead of a C-channel map at
full resolution (on n=36 rgb a full map made a spectral thesis step many
times longer: docs/results.md, "Spectral defaults").

Profiles are centred on a mean profile, set once from the first batch the
network trains on (a data-dependent initialisation kept as a buffer, so it
travels with the weights). Uncentred, an rgb row's sum is dominated by how
many walls it crosses, and the detector must first learn to be blind to
every background colour.

With ``rate`` > 0 the positions are also standardised, by a running mean and
standard deviation that every ``calibrate`` call moves at that rate (the
spectral network calls it on each iteration's state batch, as its Cholesky
layer moves its covariance). Before the detectors sharpen, the positions
barely move with the agent, and on n=36 rgb the thesis step then drove the
quotient to 0 on float32 round-off and learned nothing more; standardised,
it learned (docs/results.md, "Spectral defaults"). The policy
calls ``calibrate`` on each update's batch before it takes the old
log-probabilities, so the inputs stay fixed within an update and move
between updates, as running observation normalisation does in other
policy-gradient implementations.

Two one-hot planes (the ``onehot`` observation: agent, goal) have, on each
axis, a profile fixed by the two objects' coordinates on that axis alone: n²
possible profiles per axis on an n×n grid. Given those coordinate pairs
(``forward``'s ``pairs``), the encoder computes the positions once for every
pair and gathers them, so a batch of any size costs one n²-row softmax. It is
the same function, value and gradient, as the direct path; on an n=36 update
the direct softmax over every step's profiles was most of the update's time.
"""

from __future__ import annotations

import torch
from torch import nn

# Detectors per network: the agent needs one, the goal (when drawn) another. More scored no
# better in the spectral network and made an n=36 step far longer (docs/results.md, "Spectral defaults").
KEYPOINTS = 4


def pair_profiles(n: int) -> torch.Tensor:
    """(n², 2n, 2): the profiles of two one-hot n×n planes, for every pair q = i·n + j of coordinates, with
    the first plane's object at i and the second's at j on both axes (only one axis of a row is read)."""
    eye = torch.eye(n)
    first, second = torch.arange(n).repeat_interleave(n), torch.arange(n).repeat(n)
    axis = torch.stack([eye[first], eye[second]], dim=-1)  # (n², n, 2)
    return torch.cat([axis, axis], dim=1)


def profiles(images: torch.Tensor) -> torch.Tensor:
    """(B, H, W, P) channels-last images → (B, W + H, P): the column sums, then the row sums."""
    return torch.cat([images.sum(1), images.sum(2)], dim=1)


class AxisSoftArgmax(nn.Module):
    """(B, W + H, P) profiles → (B, 2C): where each of C learned detectors fires, x then y.

    In [-1, 1], or standardised when ``rate`` > 0 (module doc).
    """

    def __init__(self, channels: int, height: int, width: int, planes: int = 3, rate: float = 0.0):
        super().__init__()
        self.width, self.rate = width, rate
        self.detect = nn.Linear(planes, channels, bias=False)  # a bias shifts every logit alike: softmax ignores it
        self.log_scale = nn.Parameter(torch.zeros(channels))  # per-detector inverse temperature, log
        self.register_buffer("xs", torch.linspace(-1, 1, width))
        self.register_buffer("ys", torch.linspace(-1, 1, height))
        self.register_buffer("centre", torch.zeros(width + height, planes))
        self.register_buffer("calibrated", torch.zeros(1))  # 1 once centred (a 1-vector: the wire carries no scalars)
        self.register_buffer("mean", torch.zeros(2 * channels))
        self.register_buffer("scale", torch.ones(2 * channels))
        if planes == 2 and width == height:  # one-hot planes: positions per coordinate pair (module doc)
            self.register_buffer("pair_table", pair_profiles(width), persistent=False)
        self.register_buffer("plane_mask", None, persistent=False)  # (P,) or None: ``blind_planes``

    def blind_planes(self, planes) -> None:
        """The detectors no longer read ``planes`` (the goal's, for a goal-blind option): their weights there
        are 0 and stay 0, held by a mask that the spec rebuilds (not a buffer of the state)."""
        mask = torch.ones(self.detect.weight.shape[1])
        mask[list(planes)] = 0.0
        with torch.no_grad():
            self.detect.weight.mul_(mask)
        self.plane_mask = mask

    @torch.no_grad()
    def calibrate(self, profile: torch.Tensor, pairs: torch.Tensor | None = None) -> None:
        """Centre on these profiles' mean, once (later calls and a restored state keep it); with ``rate``,
        set the positions' mean and spread from this batch, then move them at ``rate`` on each later call.
        ``pairs`` as in ``forward``."""
        first = not self.calibrated.item()
        if first:
            self.centre.copy_(profile.mean(0))
            self.calibrated.fill_(1.0)
        if self.rate > 0:
            f = self._positions(profile) if pairs is None else self._pair_positions(pairs)
            a = 1.0 if first else self.rate
            self.mean.mul_(1 - a).add_(a * f.mean(0))
            self.scale.mul_(1 - a).add_(a * f.std(0).clamp_min(1e-6))

    def _positions(self, profile: torch.Tensor) -> torch.Tensor:
        b, w = profile.shape[0], self.width
        # the softmax runs over the last, contiguous axis: over the middle one it took most of an update
        weight = self.detect.weight if self.plane_mask is None else self.detect.weight * self.plane_mask
        scaled = weight.T * self.log_scale.exp()  # (P, C)
        logits = ((profile - self.centre) @ scaled).transpose(1, 2)  # (B, C, W + H)
        if self.xs.shape[0] == self.ys.shape[0]:  # square: both axes in one softmax
            p = torch.softmax(logits.reshape(b, -1, 2, w), dim=-1)  # (B, C, 2, W)
            pos = (p * torch.stack([self.xs, self.ys])).sum(-1)  # (B, C, 2)
            return pos.transpose(1, 2).reshape(b, -1)  # every detector's x, then every y
        xs = torch.softmax(logits[..., :w], dim=-1) @ self.xs
        ys = torch.softmax(logits[..., w:], dim=-1) @ self.ys
        return torch.cat([xs, ys], dim=1)

    def _pair_positions(self, pairs: torch.Tensor) -> torch.Tensor:
        table = self._positions(self.pair_table)  # (n², 2C): every pair's x positions, then its y positions
        c = table.shape[1] // 2
        return torch.cat([table[pairs[:, 0], :c], table[pairs[:, 1], c:]], dim=1)

    def forward(self, profile: torch.Tensor, pairs: torch.Tensor | None = None) -> torch.Tensor:
        """``pairs`` (B, 2) long, for profiles of two one-hot planes only: per axis (columns, then rows), the
        first plane's coordinate · n + the second's. Either way the same positions (module doc)."""
        if pairs is not None and not hasattr(self, "pair_table"):
            raise ValueError("coordinate pairs need profiles of two one-hot planes on a square grid")
        f = self._positions(profile) if pairs is None else self._pair_positions(pairs)
        return (f - self.mean) / self.scale if self.rate > 0 else f
