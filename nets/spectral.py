"""The spectral network: F_θ with a constant first output and a Cholesky output layer.

Built from a ``spectral`` ModelSpec (protocol.models) by ``build_spectral``:
the spectral worker trains it and publishes its weights, and whoever reads
eigenfunctions from those weights builds it here.

Raw outputs Ŷ = [1, F_θ(x)] (k columns; the first eigenvector of L is
constant). The Cholesky layer keeps a running covariance
Σ ← (1 − α) Σ + α ŶᵀŶ / m over state batches and outputs Y = Ŷ C⁻ᵀ with
Σ = C Cᵀ, so Y has identity covariance under the running estimate. It moves
at rate α rather than being recomputed from every batch (SpectralNet's
choice, available with α = 1). Factorisation uses ``cholesky_ex`` with
growing jitter, so a rank-deficient batch never produces NaNs.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from protocol.messages import ModelSpec

from . import keypoints


def mlp(d_in: int, hidden: list[int], d_out: int) -> nn.Sequential:
    layers, last = [], d_in
    for h in hidden:
        layers += [nn.Linear(last, h), nn.Tanh()]
        last = h
    layers.append(nn.Linear(last, d_out))
    return nn.Sequential(*layers)


RGB_ENCODERS = ("flatten", "keypoints")


def rgb_features(encoder: str, size: int, channels: int) -> tuple[nn.Module, int]:
    """The CNN in front of the MLP for rgb frames, and its output width (``channels``: flatten's width)."""
    if encoder == "flatten":
        return nn.Sequential(
            nn.Conv2d(3, channels, 3, padding=1), nn.ReLU(),
            nn.Conv2d(channels, channels, 3, stride=2, padding=1), nn.ReLU(), nn.Flatten()), \
            channels * math.ceil(size / 2) ** 2
    if encoder == "keypoints":
        # centred (uncentred profiles learned far slower) and standardised at the Cholesky layer's
        # default rate (keypoints.py; docs/results.md, "Spectral defaults")
        return keypoints.AxisSoftArgmax(keypoints.KEYPOINTS, size, size, rate=0.05), 2 * keypoints.KEYPOINTS
    raise ValueError(f"rgb encoder must be one of {', '.join(RGB_ENCODERS)}; got {encoder!r}")


class PlanePositions(nn.Module):
    """The (row, col) centre of mass of each onehot plane, scaled to [0, 1]: (B, C, n, n) → (B, 2C).

    For the agent's plane, with its one lit cell, that is the agent's cell as coordinates. Read
    flat, a onehot plane gives the MLP one unrelated input per cell and no sense of which cells
    are near, and it learned far slower (docs/results.md, "The spectral worker").
    """

    def __init__(self, size: int):
        super().__init__()
        self.register_buffer("grid", torch.arange(size, dtype=torch.float32) / max(size - 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mass = x.sum(dim=(2, 3)).clamp_min(1e-6)  # (B, C); an empty plane gives 0, not NaN
        rows = (x.sum(dim=3) * self.grid).sum(-1) / mass
        cols = (x.sum(dim=2) * self.grid).sum(-1) / mass
        return torch.cat([rows, cols], dim=1)


class SpectralNetwork(nn.Module):
    """k outputs, the first constant; ``obs`` is coords, onehot, rgb or vector (float features as given).

    ``encoder`` (rgb and onehot): ``keypoints`` reads where things are (rgb: learned colour detectors;
    onehot: each plane's position), ``flatten`` the raw pixels or planes."""

    def __init__(self, obs: str, obs_shape, size: int, k: int, hidden=(128, 128, 128), channels: int = 16,
                 encoder: str = "flatten"):
        super().__init__()
        if k < 2:
            raise ValueError(f"k must be >= 2 (the constant plus at least one eigenfunction), got {k}")
        self.obs, self.size, self.k = obs, int(size), int(k)
        self.profiled = obs == "rgb" and encoder == "keypoints"
        if obs == "rgb":
            self.features, d_in = rgb_features(encoder, self.size, channels)
        elif obs == "onehot" and encoder == "keypoints" and len(obs_shape) == 3:  # planes, not a flat onehot vector
            self.features, d_in = PlanePositions(self.size), 2 * int(obs_shape[0])
        else:
            self.features = nn.Flatten()
            d_in = int(torch.tensor(obs_shape).prod())
        self.body = mlp(d_in, list(hidden), k - 1)

    def preprocess(self, obs) -> torch.Tensor:
        x = torch.as_tensor(obs)
        if self.obs == "coords":
            return x.float() / (self.size - 1)
        if self.obs in ("onehot", "vector"):
            return x.float()
        if self.profiled:
            return keypoints.profiles(x.float() / 255.0)
        return x.permute(0, 3, 1, 2).float() / 255.0

    def calibrate(self, x: torch.Tensor) -> None:
        """Data-dependent initialisation from a preprocessed state batch (the keypoints encoder's statistics)."""
        if self.profiled:
            self.features.calibrate(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Ŷ: (m, k), first column all ones."""
        f = self.body(self.features(x))
        return torch.cat([torch.ones(f.shape[0], 1, dtype=f.dtype), f], dim=1)


def safe_cholesky(sigma: torch.Tensor, jitter: float = 1e-6, tries: int = 8) -> torch.Tensor:
    """Lower Cholesky factor of a symmetric PSD matrix, adding jitter until it succeeds."""
    eye = torch.eye(sigma.shape[0], dtype=sigma.dtype)
    scale = float(sigma.detach().diagonal().abs().mean().clamp_min(1e-12))
    for i in range(tries):
        c, info = torch.linalg.cholesky_ex(sigma + (jitter * 10 ** i if i else 0.0) * scale * eye)
        if int(info) == 0 and torch.isfinite(c).all():
            return c
    return torch.sqrt(torch.tensor(scale)) * eye  # give up gracefully: whitening becomes a rescale


class CholeskyLayer(nn.Module):
    def __init__(self, k: int, alpha: float = 0.05):
        super().__init__()
        if not 0 < alpha <= 1:
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        self.alpha = alpha
        self.register_buffer("sigma", torch.eye(k))
        self.register_buffer("factor", torch.eye(k))

    @torch.no_grad()
    def update(self, y_raw: torch.Tensor, alpha: float | None = None) -> None:
        a = self.alpha if alpha is None else alpha
        batch = y_raw.T @ y_raw / y_raw.shape[0]
        if torch.isfinite(batch).all():
            self.sigma.mul_(1 - a).add_(a * batch)
        self.factor.copy_(safe_cholesky(self.sigma))

    def forward(self, y_raw: torch.Tensor) -> torch.Tensor:
        """Y = Ŷ C⁻ᵀ (C fixed: it is the layer's weight, not a function of this batch)."""
        return torch.linalg.solve_triangular(self.factor, y_raw.T, upper=False).T



def build_spectral(spec: ModelSpec) -> nn.ModuleDict:
    """``net`` (SpectralNetwork) and ``chol`` (CholeskyLayer): the modules whose state a spectral Weights carries."""
    if spec.arch != "spectral":
        raise ValueError(f"model arch {spec.arch!r} is not 'spectral'")
    p = spec.params
    missing = {"obs", "obs_shape", "size", "k", "hidden", "channels"} - p.keys()
    if missing:
        raise ValueError(f"spectral model spec is missing {', '.join(sorted(missing))}")
    # specs from before the keypoints encoder carry no "encoder": theirs was flatten
    net = SpectralNetwork(p["obs"], p["obs_shape"], int(p["size"]), int(p["k"]), list(p["hidden"]), int(p["channels"]),
                          encoder=str(p.get("encoder", "flatten")))
    return nn.ModuleDict({"net": net, "chol": CholeskyLayer(int(p["k"]))})


def sequential_quotient(y_states: torch.Tensor, y_u: torch.Tensor, y_v: torch.Tensor,
                        edges_per_state: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Σ_j R_j with R_j = Tr((Y_jᵀY_j)⁻¹ Y_jᵀ L Y_j) over the first j columns, from samples.

    ``y_states`` (m, k) are outputs at uniformly sampled states (the
    covariance), ``y_u``/``y_v`` at both ends of uniformly sampled edges;
    ``edges_per_state`` = |E| / |S| scales the edge mean to YᵀLY / |S|. Returns
    (the objective, the per-column Rayleigh estimates diag(M) under A = I).
    """
    k = y_states.shape[1]
    # In float64 and through one Cholesky factor of A: Tr(A_j⁻¹ M_j) is then the sum
    # of the first j diagonal entries of L_A⁻¹ M L_A⁻ᵀ. k separate float32 solves let
    # a network drive nearly collinear columns into round-off and "beat" Σ λ_i.
    a = (y_states.T @ y_states).double() / y_states.shape[0]
    d = (y_u - y_v).double()
    m = edges_per_state * d.T @ d / d.shape[0]
    # relative jitter only: an absolute one would let the network win by shrinking its outputs
    a = a + 1e-9 * a.diagonal().mean().detach() * torch.eye(k, dtype=a.dtype)
    chol, info = torch.linalg.cholesky_ex(a)
    if int(info) != 0:
        chol = safe_cholesky(a)
    half = torch.linalg.solve_triangular(chol, m, upper=False)
    whitened = torch.linalg.solve_triangular(chol, half.T, upper=False)  # L_A⁻¹ M L_A⁻ᵀ (symmetric)
    weights = torch.arange(k, 0, -1, dtype=a.dtype)
    total = (weights * whitened.diagonal()).sum().to(y_states.dtype)
    return total, m.diagonal().detach().to(y_states.dtype)


def eigenoption_reward(phi_s: torch.Tensor, phi_next: torch.Tensor, i: int, sign: int = 1) -> torch.Tensor:
    """Intrinsic reward r_i(s, s') = ±(φ_i(s') − φ_i(s)) for a batch of transitions."""
    if sign not in (1, -1):
        raise ValueError("sign must be +1 or -1 (an eigenvector's sign is arbitrary)")
    return sign * (phi_next[:, i] - phi_s[:, i])
