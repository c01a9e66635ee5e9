"""Stable-Baselines3 models as a :class:`Policy`: ``PPO`` or sb3-contrib ``MaskablePPO``.

A model trained on this environment with an ``MlpPolicy`` has the same shape as our
actor-critic; its weights are copied as they are (optional extra ``sb3``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from gymnasium import spaces
from torch import nn

from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.env.encoding import get_encoder
from shared_autonomy.env.layout import load_layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.errors import ConfigError, DependencyNotInstalled
from shared_autonomy.policy.network import Policy, PolicyConfig


def policy_from_sb3(
    path_or_model: Any,
    layout: str = "paper",
    encoder: str = "paper",
    temperature: float = 5.0,
) -> Policy:
    """Load an SB3 ``PPO`` or sb3-contrib ``MaskablePPO`` (a ``.zip`` path or a model).

    The MLP weights are copied as they are; the action head is multiplied by
    ``temperature`` so that ``softmax(logits / T)`` reproduces SB3's probabilities exactly
    on permissible actions (renormalised over them when the model is a plain ``PPO``,
    which does not mask).

    Raises:
        DependencyNotInstalled: Stable-Baselines3 is missing (extra ``sb3``).
        ConfigError: the model is not an MLP actor-critic of this kind, or its observation
            width does not match ``encoder`` on ``layout``.
    """
    model = _load_sb3(path_or_model)
    space = getattr(model, "action_space", None)
    if not isinstance(space, spaces.Discrete) or int(space.n) != N_ACTIONS:
        raise ConfigError(
            f"from_sb3: the model acts in {space!r}; a policy here chooses one of the "
            f"{N_ACTIONS} task-level actions (L, R, F, B): train it on the feller-buncher "
            "environment (its Discrete(4) action space)"
        )
    sb3_policy = model.policy
    pi, vf, activation = _mlp_layers(sb3_policy)
    tables = WorldTables.of(load_layout(layout))
    obs_dim = get_encoder(encoder).size(tables)
    if pi[0].in_features != obs_dim:
        raise ConfigError(
            f"from_sb3: the model reads observations of width {pi[0].in_features}, the "
            f"{encoder!r} encoder on layout {layout!r} gives {obs_dim}: pass the layout "
            "and encoder it was trained with"
        )
    config = PolicyConfig(
        actor_hidden=tuple(m.out_features for m in pi),
        critic_hidden=tuple(m.out_features for m in vf),
        activation=activation,
        temperature=temperature,
    )
    policy = Policy(obs_dim, config, encoder_name=encoder, layout_name=tables.layout.name, seed=0)
    actor = [m for m in policy.net.actor if isinstance(m, nn.Linear)]
    critic = [m for m in policy.net.critic if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for ours, theirs in zip(actor[:-1], pi, strict=True):
            ours.weight.copy_(theirs.weight)
            ours.bias.copy_(theirs.bias)
        actor[-1].weight.copy_(sb3_policy.action_net.weight * temperature)
        actor[-1].bias.copy_(sb3_policy.action_net.bias * temperature)
        for ours, theirs in zip(critic[:-1], vf, strict=True):
            ours.weight.copy_(theirs.weight)
            ours.bias.copy_(theirs.bias)
        critic[-1].weight.copy_(sb3_policy.value_net.weight)
        critic[-1].bias.copy_(sb3_policy.value_net.bias)
    policy.refresh()
    policy.metadata = {"source": f"sb3:{type(model).__name__}"}
    return policy


def _mlp_layers(sb3_policy: Any) -> tuple[list[nn.Linear], list[nn.Linear], str]:
    """The hidden linear layers of the model's pi and vf nets, and its activation's name."""
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if not isinstance(sb3_policy.features_extractor, FlattenExtractor):
        raise ConfigError(
            "from_sb3: the model's features extractor is "
            f"{type(sb3_policy.features_extractor).__name__}; only MlpPolicy "
            "(FlattenExtractor) models can be loaded"
        )
    activation = {nn.Tanh: "tanh", nn.ReLU: "relu"}.get(sb3_policy.activation_fn)
    if activation is None:
        raise ConfigError(
            f"from_sb3: activation_fn {sb3_policy.activation_fn.__name__} is not supported; "
            "use nn.Tanh or nn.ReLU"
        )
    extractor = sb3_policy.mlp_extractor
    pi = [m for m in extractor.policy_net if isinstance(m, nn.Linear)]
    vf = [m for m in extractor.value_net if isinstance(m, nn.Linear)]
    if not pi or not vf:
        raise ConfigError("from_sb3: the model needs hidden layers in both pi and vf nets")
    return pi, vf, activation


def _load_sb3(path_or_model: Any) -> Any:
    try:
        from stable_baselines3 import PPO
    except ImportError:
        raise DependencyNotInstalled("Stable-Baselines3", "sb3", "needed by from_sb3") from None
    if not isinstance(path_or_model, str | Path):
        return path_or_model
    path = Path(path_or_model)
    if not path.is_file() and path.with_suffix(".zip").is_file():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise ConfigError(f"from_sb3: model file {str(path)!r} does not exist")
    errors = []
    try:
        from sb3_contrib import MaskablePPO

        return MaskablePPO.load(path, device="cpu")
    except ImportError:
        pass
    except Exception as error:
        errors.append(f"MaskablePPO: {error}")
    try:
        return PPO.load(path, device="cpu")
    except Exception as error:
        errors.append(f"PPO: {error}")
    raise ConfigError(
        f"from_sb3: {str(path)!r} is neither a PPO nor a MaskablePPO model ({'; '.join(errors)})"
    )
