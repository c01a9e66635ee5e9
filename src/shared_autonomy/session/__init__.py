"""The per-step arbitration loop (Algorithm 2 inside Algorithm 1's episode loop).

- :mod:`.loop`: :class:`Session`, one operator, one policy, one experiment, step by step;
- :mod:`.decision`: what the autonomy asks (:class:`PolicyLike`) and shows (:class:`Decision`);
- :mod:`.result`: :class:`EpisodeResult`, an episode's records and its §6.3 metrics.
"""

from shared_autonomy.session.decision import Decision, PolicyLike, UniformPolicy, behaviour_prob
from shared_autonomy.session.loop import Session
from shared_autonomy.session.result import EpisodeResult

__all__ = ["Decision", "EpisodeResult", "PolicyLike", "Session", "UniformPolicy", "behaviour_prob"]
