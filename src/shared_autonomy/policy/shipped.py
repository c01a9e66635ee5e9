"""The shipped base policies π0, and the base policy a study starts from.

``shared_autonomy/data`` holds one checkpoint per ``(layout, variant)``
(:data:`SHIPPED_POLICIES`); :func:`load_base_policy` reads one. A study names its policy
``"base"`` (the layout's shipped π0) or a checkpoint path (:func:`resolve_policy`); a layout
that ships none gets one made once by the shipped recipe and cached
(:func:`trained_base_policy`, :func:`with_base_policy`).
"""

from __future__ import annotations

import functools
import hashlib
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from shared_autonomy.env.layout import load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.policy.network import Policy

if TYPE_CHECKING:  # the study imports this module, not the other way round
    from shared_autonomy.study.config import StudyConfig


@dataclass(frozen=True)
class _Shipped:
    file: str
    description: str = field(default="")


#: The base policies shipped in ``shared_autonomy/data`` per ``(layout, variant)``.
SHIPPED_POLICIES: dict[tuple[str, str], _Shipped] = {
    ("paper", "suboptimal"): _Shipped(
        "base_policy_paper.pt",
        "the study's π0: pre-trained without a human, then made sub-optimal on purpose by "
        "the documented handicap of shared_autonomy.suboptimal (paper §7.1)",
    ),
    ("paper", "solved"): _Shipped(
        "base_policy_paper_solved.pt", "pre-trained until solved (≥ 95 % of the optimal return)"
    ),
}


def load_base_policy(layout: str = "paper", variant: str = "suboptimal") -> Policy:
    """The shipped base policy π0 of ``layout``.

    ``variant="suboptimal"`` (default) is the study's starting point: the paper fine-tunes
    "a pre-trained, intentionally sub-optimal model" (§7.1), so that the long-horizon
    updates have room to show; it is made by :func:`shared_autonomy.suboptimal.pretrain_suboptimal`
    (``shared-autonomy pretrain --seed 0 --suboptimal``). ``variant="solved"`` is a PPO run
    (with simulated operators in the loop) trained until the greedy policy reaches 95 % of the
    planner's optimal return.

    Raises:
        ConfigError: no policy ships for this layout and variant.
    """
    entry = SHIPPED_POLICIES.get((layout, variant))
    if entry is None:
        shipped = ", ".join(f"{lay}/{var}" for lay, var in sorted(SHIPPED_POLICIES))
        raise ConfigError(
            f"no base policy ships for layout {layout!r}, variant {variant!r} (shipped: "
            f"{shipped}); train one with `shared-autonomy pretrain --layout {layout}`"
        )
    resource = resources.files("shared_autonomy") / "data" / entry.file
    return load_cached(Path(str(resource)))


def load_cached(path: Path) -> Policy:
    """``Policy.load(path)``, read once per process: a copy of the policy first read (every
    run of a study starts from the same π0, and a copy costs a fifth of a read). A file
    changed since (another size or modification time) is read again."""
    stat = path.stat()
    return _read(str(path.resolve()), stat.st_mtime_ns, stat.st_size).copy()


@functools.lru_cache(maxsize=8)
def _read(path: str, mtime_ns: int, size: int) -> Policy:
    """The policy at ``path`` as it was at ``(mtime_ns, size)``; never handed out itself."""
    return Policy.load(Path(path))


def ships_base_policy(layout_arg: str) -> bool:
    """A base policy ships for exactly this layout (a file named like a shipped layout but
    with other contents does not count)."""
    layout = load_layout(layout_arg)
    if (layout.name, "suboptimal") not in SHIPPED_POLICIES:
        return False
    return layout == load_layout(layout.name)


def trained_base_policy(layout_arg: str, seed: int) -> Path:
    """A base policy for a layout that ships none: made once by the shipped recipe, cached.

    The recipe is the shipped policy's (``shared-autonomy pretrain --suboptimal``: PPO
    without a human, then the documented handicap of :mod:`shared_autonomy.suboptimal`),
    seeded by the study seed, so it is the same policy on every machine. The cache key holds
    the layout's full contents, not only its name.
    """
    from shared_autonomy.suboptimal import HabitConfig, pretrain_suboptimal

    layout = load_layout(layout_arg)
    digest = hashlib.sha256(repr(layout).encode()).hexdigest()[:16]
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "shared-autonomy"
    path = root / f"base_policy_{layout.name}_{digest}_seed{seed}_suboptimal.pt"
    if not path.is_file():
        print(
            f"no base policy ships for layout {layout.name!r}: making one by the shipped recipe "
            f"(seed {seed}, cached as {path})"
        )
        habit = HabitConfig()
        result = pretrain_suboptimal(layout_arg, seed=seed, habit=habit)
        if not result.greedy_success:
            raise ConfigError(
                f"the sub-optimal base policy made for layout {layout.name!r} does not complete "
                "the task greedily: train one with `shared-autonomy pretrain --layout "
                f"{layout_arg} --suboptimal` (a larger --steps) and pass it as --policy"
            )
        result.policy.save(path, metadata=result.metadata(layout, habit))
    return path


def with_base_policy(config: StudyConfig) -> StudyConfig:
    """``config`` with ``policy = "base"`` made concrete where the layout ships no policy."""
    if config.policy != "base" or ships_base_policy(config.layout):
        return config
    return config.with_overrides(policy=str(trained_base_policy(config.layout, config.seed)))


def resolve_policy(config: StudyConfig) -> tuple[Policy, str]:
    """The study's base policy and how it is named in the database."""
    if config.policy == "base":
        layout = load_layout(config.layout).name
        return load_base_policy(layout), f"base:{layout}"
    path = Path(config.policy)
    if not path.is_file():
        raise ConfigError(
            f"--policy {config.policy!r} is not a checkpoint file; give a file written by "
            "`shared-autonomy pretrain`, or 'base' for the layout's shipped policy"
        )
    return load_cached(path), str(path.resolve())
