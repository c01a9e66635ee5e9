"""Block X, long-horizon fine-tuning: the shared PPO of Algorithm 1 (lines 1–3, 15–29).

One long-horizon step is one episode (paper §3.3). After it, :meth:`SharedPPO.update` trains
the policy on the shared rollout buffer and returns :class:`UpdateStats`:

1. **Advantages** (line 20) by GAE over the episode in protocol order, from ``V_φ`` and the
   shaped reward ``R`` (Eq. 4). An overridden step has ``next_obs == obs`` (the world
   returned to ``s``) and is followed in the sequence by what was done instead from ``s``.
   The executed steps form the GAE chain; the overridden one is a branch off it whose
   advantage is its one-step ``δ = R + γ V(s) − V(s)``: the future after ``s`` belongs to
   the replacement action, and chaining it through the override would credit the
   overridden action with it (see :func:`~shared_autonomy.ppo.gae`). The last step
   bootstraps from ``V(s')`` when the episode was truncated, not when it terminated.
2. **Samples**: the episode's transitions (fresh) and the samples retained from earlier
   episodes for the human signal they carry (re-used), see :mod:`shared_autonomy.buffer`.
3. **Clipped surrogate** (line 22), ``L = u · w · min(ρ A, clip(ρ, 1 − ε, 1 + ε) A)``:

   - fresh sample: ``ρ = π_θ(a|s) / μ`` with ``μ`` the stored behaviour probability (the
     probability of the executed action under what chose it: π0, the SHFT posterior, 1 for
     a human direct action), ``w = 1``;
   - re-used sample: its ``μ`` is stale (the policy has changed since), so the ratio is taken
     against the policy at the start of this update, ``ρ = π_θ(a|s) / π_old(a|s)``, and the
     sample is importance-corrected by the truncated weight ``w = min(c̄, π_old(a|s) / μ)``
     (``c̄ = reuse_weight_cap``, 1 by default, as V-trace / Retrace truncate). Before
     truncation ``w ρ = π_θ / μ``: the same objective a fresh sample has, with the trust
     region centred on the current policy. Its advantage is ``G − V_φ(s)``, ``G`` the
     λ-return target stored when its episode was trained on.
   - priority: ``u = 1`` for a fresh sample; a re-used one weighs its normalised priority
     ``u = (p / max p) ** α``, the maximum taken over the retained samples
     (:meth:`SharedRolloutBuffer.priority_weights`): the priorities of prioritized
     experience replay (Schaul et al. 2016), used as PTR-PPO replays old trajectories by
     priority under truncated importance weights (Liang et al. 2021). Both papers sample by
     priority; with every sample used in every epoch we weight instead, which is that
     sampling's expectation. ``u`` multiplies the truncated weight ``w``; ``α = 0`` gives
     ``u = 1`` and the unweighted loss exactly.
4. **Value regression** (line 25) ``mean(u · m · (V_φ(s) − G)²)`` (``m`` = 0 on overridden
   samples, see :class:`_Batch`) and an **entropy bonus**. The value regression is weighted
   by priority too, as sampling by priority would weight it: a re-used target ``G`` was
   computed under an older policy and ``V_φ``, and ageing lowers its pull on ``V_φ`` as it
   lowers its pull on π, relative to the other retained samples (``u`` is normalised by the
   largest priority retained: a sample retained alone, or samples all of one age, keep
   ``u = 1`` at every age). (The truncated weight ``w`` stays off the value loss, as before.)
5. **Epochs until converged**: after each pass over the samples in minibatches of 5, stop
   when the exact KL(π_old ‖ π_θ) over the samples exceeds ``target_kl`` (by default
   never: SB3's PPO, whose settings the paper takes, has no KL stop) or the full-batch loss
   improved by less than ``plateau_tol`` (relative), at most ``max_epochs`` passes.
6. **Safety**: a non-finite loss, gradient or parameter rejects the whole update (with an
   :class:`UpdateRejectedWarning`); the policy stays bit-identical to before.

The per-minibatch work runs on a small engine of its own (:mod:`.engine`) rather than torch
autograd: flat float32 parameters and a hand-written backward pass, compiled with numba
(:mod:`shared_autonomy.sppo._fast`), one call per pass for every minibatch's gradient, norm
clip and Adam step. With minibatches of 5 the cost of autograd is dispatch, not arithmetic;
``bench/update_latency.py`` measures the engine beside torch autograd on the same steps (on
2026-12-16, an update of 330 samples: p50 about 80 ms against 100–140 ms, and autograd's p95
in seconds). Its gradients equal torch autograd's on the same loss
(checked in ``tests/test_sppo.py``); full-batch evaluations (KL, loss, values) use numpy.
Each update starts
a fresh Adam state: the policy may be swapped or reloaded between long-horizon steps.
Advantages are divided by their root mean square (``normalize_advantage``), not centred.

>>> import numpy as np
>>> from shared_autonomy.sppo import gae
>>> adv, ret = gae(np.array([1.0, 0.0, 2.0]), np.array([0.5, 0.4, 0.3]),
...                np.array([0.4, 0.3, 9.9]), np.array([False, False, True]),
...                np.array([False, False, False]), gamma=0.9, lam=0.5)
>>> adv.round(5).tolist(), ret.round(5).tolist()
([1.14575, 0.635, 1.7], [1.64575, 1.035, 2.0])
"""

from shared_autonomy.ppo import gae, single_threaded_blas
from shared_autonomy.sppo.algorithm import SharedPPO
from shared_autonomy.sppo.config import SPPOConfig, UpdateRejectedWarning, UpdateStats
from shared_autonomy.sppo.samples import UpdateSamples, update_samples

__all__ = [
    "SPPOConfig",
    "SharedPPO",
    "UpdateRejectedWarning",
    "UpdateSamples",
    "UpdateStats",
    "gae",
    "single_threaded_blas",
    "update_samples",
]
