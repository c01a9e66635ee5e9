"""The masked actor-critic (paper §3.2): :class:`PolicyConfig`, the torch networks and
:class:`Policy`, with a torch path to train and a numpy path to decide.

The actor is an MLP (2 × 64, tanh, paper defaults) whose logits go through a softmax at
temperature 5 after masking: impermissible actions get logit −∞, hence probability exactly 0.
The critic ``V_φ`` is a separate MLP of the same shape.

Two forward paths give the same numbers:

- **torch** (:meth:`Policy.torch_log_probs`, :meth:`Policy.torch_values`), used to train;
- **numpy** (:meth:`Policy.probabilities`, :meth:`Policy.value`), used at every protocol
  step: float64 copies of the weights are cached and refreshed by :meth:`Policy.refresh`
  after each update. A batch goes through numpy (BLAS); one state, the per-step decision,
  through one compiled call (:func:`shared_autonomy._kernels.masked_softmax_one`), a few
  microseconds and no torch dispatch.

The checkpoint file format is :mod:`shared_autonomy.policy.checkpoint`, Stable-Baselines3
loading :mod:`shared_autonomy.policy.sb3`; :class:`Policy` reaches both through its methods.

>>> import numpy as np
>>> policy = Policy(obs_dim=47, seed=0)
>>> policy.value(np.zeros((3, 47), dtype=np.float32)).shape
(3,)
"""

from __future__ import annotations

import copy as _copy
import hashlib
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from shared_autonomy._kernels import layer_table, masked_softmax_one
from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.errors import ConfigError, InvalidActionError
from shared_autonomy.policy.archive import CheckpointError

FloatArray = NDArray[np.float64]

_ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


@dataclass(frozen=True)
class PolicyConfig:
    """Architecture of the actor-critic (defaults: the paper's §3.2)."""

    actor_hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the actor MLP (paper: 2 layers of 64)."""
    critic_hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the critic MLP ``V_φ``."""
    activation: str = "tanh"
    """Hidden activation, ``tanh`` (SB3's default for PPO) or ``relu``."""
    temperature: float = 5.0
    """Softmax temperature over the masked logits (paper: 5); higher is flatter."""

    def __post_init__(self) -> None:
        for name in ("actor_hidden", "critic_hidden"):
            widths = tuple(getattr(self, name))
            if not widths or any(int(w) < 1 for w in widths):
                raise ConfigError(
                    f"PolicyConfig.{name} = {widths} must be a non-empty tuple of positive widths"
                )
            object.__setattr__(self, name, tuple(int(w) for w in widths))
        if self.activation not in _ACTIVATIONS:
            raise ConfigError(
                f"PolicyConfig.activation = {self.activation!r} is not one of "
                f"{', '.join(sorted(_ACTIVATIONS))}"
            )
        if not (math.isfinite(self.temperature) and self.temperature > 0):
            raise ConfigError(
                f"PolicyConfig.temperature = {self.temperature} must be a positive number"
            )

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> PolicyConfig:
        known = {"actor_hidden", "critic_hidden", "activation", "temperature"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise CheckpointError(f"policy config field {unknown[0]!r} is unknown")
        values = dict(data)
        for name in ("actor_hidden", "critic_hidden"):
            if name in values:
                values[name] = tuple(int(w) for w in values[name])
        return PolicyConfig(**values)


def _mlp(sizes: list[int], activation: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(_ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """The torch networks: ``actor`` (logits before the temperature) and ``critic``."""

    def __init__(self, obs_dim: int, config: PolicyConfig) -> None:
        super().__init__()
        self.actor = _mlp([obs_dim, *config.actor_hidden, N_ACTIONS], config.activation)
        self.critic = _mlp([obs_dim, *config.critic_hidden, 1], config.activation)

    def reset_parameters(self, generator: torch.Generator) -> None:
        """Orthogonal initialisation as in SB3/cleanrl PPO: gain √2 hidden, 0.01 actor head,
        1 critic head, zero biases."""
        for net, head_gain in ((self.actor, 0.01), (self.critic, 1.0)):
            linears = [m for m in net if isinstance(m, nn.Linear)]
            for k, layer in enumerate(linears):
                gain = head_gain if k == len(linears) - 1 else math.sqrt(2.0)
                weight = torch.empty_like(layer.weight)
                _orthogonal(weight, gain, generator)
                with torch.no_grad():
                    layer.weight.copy_(weight)
                    layer.bias.zero_()


def _orthogonal(tensor: torch.Tensor, gain: float, generator: torch.Generator) -> None:
    rows, cols = tensor.shape
    flat = torch.randn(max(rows, cols), min(rows, cols), generator=generator)
    q, r = torch.linalg.qr(flat)
    q = q * torch.sign(torch.diagonal(r))
    if rows < cols:
        q = q.T
    with torch.no_grad():
        tensor.copy_(gain * q[:rows, :cols])


def masked_log_softmax(
    logits: torch.Tensor, mask: torch.Tensor, temperature: float
) -> torch.Tensor:
    """``log softmax(logits / T)`` with masked entries at −∞ (probability exactly 0)."""
    scaled = (logits / temperature).masked_fill(~mask, float("-inf"))
    return torch.log_softmax(scaled, dim=-1)


def _check_masks(mask: NDArray[np.bool_]) -> None:
    empty = ~mask.any(axis=-1)
    if np.any(empty):
        raise InvalidActionError(
            "mask has a row with every action masked: at least one action must be permissible"
        )


class Policy:
    """The base policy π0: masked actor-critic with torch training and a numpy decision path.

    Args:
        obs_dim: width of the encoded observation (``Encoder.size(tables)``).
        config: architecture (paper defaults).
        encoder_name: name of the encoder the policy reads (checked when loading into a session).
        layout_name: name of the layout it was trained on.
        seed: seed of the orthogonal initialisation (``None``: torch's global generator).
    """

    def __init__(
        self,
        obs_dim: int,
        config: PolicyConfig | None = None,
        encoder_name: str = "paper",
        layout_name: str = "paper",
        seed: int | None = None,
    ) -> None:
        if int(obs_dim) < 1:
            raise ConfigError(f"obs_dim = {obs_dim} must be at least 1")
        self.obs_dim = int(obs_dim)
        self.config = config if config is not None else PolicyConfig()
        self.encoder_name = str(encoder_name)
        self.layout_name = str(layout_name)
        self.net = ActorCritic(self.obs_dim, self.config)
        generator = torch.Generator()
        generator.manual_seed(int(seed) if seed is not None else int(torch.randint(0, 2**31, ())))
        self.net.reset_parameters(generator)
        self.metadata: dict[str, Any] = {}
        self._actor_np: list[tuple[FloatArray, FloatArray]] = []
        self._actor_scaled: list[tuple[FloatArray, FloatArray]] = []
        self._critic_np: list[tuple[FloatArray, FloatArray]] = []
        self.refresh()

    # ------------------------------------------------------------------ numpy path

    def refresh(self) -> None:
        """Re-cache the numpy copies of the weights (call after changing the torch weights)."""

        def cache(net: nn.Sequential) -> list[tuple[FloatArray, FloatArray]]:
            return [
                (
                    m.weight.detach().numpy().astype(np.float64).T.copy(),
                    m.bias.detach().numpy().astype(np.float64).copy(),
                )
                for m in net
                if isinstance(m, nn.Linear)
            ]

        self._actor_np = cache(self.net.actor)
        self._critic_np = cache(self.net.critic)
        # The actor with its head divided by the temperature: softmax(logits / T) directly.
        head_w, head_b = self._actor_np[-1]
        inv_t = 1.0 / self.config.temperature
        self._actor_scaled = [*self._actor_np[:-1], (head_w * inv_t, head_b * inv_t)]
        self._relu = self.config.activation == "relu"
        # The same scaled actor as one flat vector for the compiled one-state kernel.
        self._actor_table = layer_table([w.shape for w, _ in self._actor_scaled])
        self._actor_flat = np.concatenate(
            [part for w, b in self._actor_scaled for part in (w.ravel(), b)]
        )

    def _forward_np(
        self, layers: Sequence[tuple[NDArray[Any], NDArray[Any]]], x: Any
    ) -> FloatArray:
        last = len(layers) - 1
        for k, (weight, bias) in enumerate(layers):
            x = x @ weight
            x += bias
            if k < last:
                x = np.maximum(x, 0.0) if self._relu else np.tanh(x, out=x)
        return x  # type: ignore[no-any-return]

    def logits(self, obs: NDArray[Any]) -> FloatArray:
        """Actor outputs before temperature and mask, numpy float64, ``(N, 4)`` or ``(4,)``."""
        return self._forward_np(self._actor_np, np.asarray(obs, dtype=np.float64))

    def probabilities(self, obs: NDArray[Any], mask: NDArray[np.bool_]) -> FloatArray:
        """π0(·|s) over the 4 actions, 0 exactly on masked ones (numpy, float64).

        Accepts a batch ``(N, D), (N, 4) → (N, 4)`` or one state ``(D,), (4,) → (4,)``.

        Raises:
            InvalidActionError: a row of ``mask`` forbids every action.
        """
        mask = np.asarray(mask, dtype=bool)
        if mask.ndim == 1:  # one decision: the per-step path, one compiled call
            if not any(mask.tolist()):
                _check_masks(mask)
            obs = np.asarray(obs)
            if obs.shape != (self.obs_dim,):
                raise ConfigError(
                    f"obs has shape {obs.shape}; this policy reads ({self.obs_dim},) "
                    "observations (or a batch (N, obs_dim) with masks (N, 4))"
                )
            if mask.shape != (N_ACTIONS,):
                raise ConfigError(f"mask has shape {mask.shape}; expected ({N_ACTIONS},)")
            probs: FloatArray = masked_softmax_one(
                self._actor_flat, self._actor_table, self._relu, obs, mask
            )
            return probs
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim or mask.shape != (len(obs), N_ACTIONS):
            raise ConfigError(
                f"obs has shape {obs.shape} and mask {mask.shape}; this policy reads a batch "
                f"(N, {self.obs_dim}) with masks (N, {N_ACTIONS}) (or one state ({self.obs_dim},) "
                f"with a mask ({N_ACTIONS},)): is it a policy of this layout and encoder?"
            )
        _check_masks(mask)
        z = self._forward_np(self._actor_scaled, obs)
        z[~mask] = -np.inf
        z -= z.max(axis=-1, keepdims=True)
        np.exp(z, out=z)
        z /= z.sum(axis=-1, keepdims=True)
        return z

    def value(self, obs: NDArray[Any]) -> FloatArray | float:
        """``V_φ(s)``: a float for one state ``(D,)``, an array ``(N,)`` for a batch."""
        v = self._forward_np(self._critic_np, np.asarray(obs, dtype=np.float64))
        if v.ndim == 1:
            return float(v[0])
        return v[:, 0]

    # ------------------------------------------------------------------ torch path

    def torch_log_probs(self, obs: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Masked log-probabilities ``(N, 4)`` (−∞ on masked actions), with gradients."""
        return masked_log_softmax(self.net.actor(obs), mask, self.config.temperature)

    def torch_values(self, obs: torch.Tensor) -> torch.Tensor:
        """``V_φ(s)`` as ``(N,)``, with gradients."""
        values: torch.Tensor = self.net.critic(obs).squeeze(-1)
        return values

    # ------------------------------------------------------------------ weights

    def copy(self) -> Policy:
        """An independent deep copy (weights, config, names, metadata)."""
        other = _copy.copy(self)
        other.net = _copy.deepcopy(self.net)
        other.metadata = _copy.deepcopy(self.metadata)
        other.refresh()
        return other

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The torch weights (detached CPU tensors)."""
        return {k: v.detach().cpu().clone() for k, v in self.net.state_dict().items()}

    def load_state_dict(self, state: Mapping[str, torch.Tensor]) -> None:
        """Replace the weights and refresh the numpy cache."""
        self.net.load_state_dict(dict(state))
        self.refresh()

    def weights_sha256(self) -> str:
        """sha256 of the weights (names, shapes and float32 bytes, in name order)."""
        return weights_hash(self.state_dict())

    def parameters_finite(self) -> bool:
        """True when no weight is NaN or infinite."""
        return all(bool(torch.isfinite(p).all()) for p in self.net.parameters())

    # ------------------------------------------------------------------ files

    def save(self, path: str | Path, metadata: Mapping[str, Any] | None = None) -> Path:
        """Write one checkpoint file atomically (see :func:`~shared_autonomy.policy.checkpoint.
        save_policy`); ``metadata`` is merged over :attr:`metadata`. Returns the path."""
        from shared_autonomy.policy.checkpoint import save_policy

        return save_policy(self, path, metadata)

    def to_bytes(self, metadata: Mapping[str, Any] | None = None) -> bytes:
        """The checkpoint file's contents (what :meth:`save` writes), without touching disk."""
        from shared_autonomy.policy.checkpoint import policy_to_bytes

        return policy_to_bytes(self, metadata)

    @classmethod
    def from_bytes(cls, data: bytes, what: str = "policy checkpoint") -> Policy:
        """The policy a checkpoint's bytes hold (see :meth:`load`)."""
        from shared_autonomy.policy.checkpoint import policy_from_bytes

        return policy_from_bytes(data, what)

    @classmethod
    def load(cls, path: str | Path) -> Policy:
        """Read a checkpoint written by :meth:`save` (or by an earlier version's torch format).

        Raises:
            CheckpointError: missing or unreadable file, another format or format version,
                or weights whose sha256 differs from the recorded one (a corrupt file).
        """
        from shared_autonomy.policy.checkpoint import load_policy

        return load_policy(path)

    @classmethod
    def from_sb3(
        cls,
        path_or_model: Any,
        layout: str = "paper",
        encoder: str = "paper",
        temperature: float = 5.0,
    ) -> Policy:
        """Load an SB3 ``PPO`` or sb3-contrib ``MaskablePPO`` (a ``.zip`` path or a model);
        see :func:`shared_autonomy.policy.sb3.policy_from_sb3`."""
        from shared_autonomy.policy.sb3 import policy_from_sb3

        return policy_from_sb3(path_or_model, layout, encoder, temperature)


def weights_hash(state: Mapping[str, torch.Tensor]) -> str:
    """sha256 of a state dict: names, shapes and float32 bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(state):
        tensor = state[name].detach().cpu().to(torch.float32).contiguous()
        digest.update(name.encode())
        digest.update(str(tuple(tensor.shape)).encode())
        digest.update(tensor.numpy().tobytes())
    return digest.hexdigest()
