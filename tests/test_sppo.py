"""The shared PPO: GAE by hand, gradients vs torch autograd, learning from overrides and
direct actions, and the non-finite guard."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
import torch

from shared_autonomy.buffer import BufferConfig, SharedRolloutBuffer
from shared_autonomy.env import Action, FellerBuncherEnv
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.errors import ConfigError
from shared_autonomy.policy import Policy, PolicyConfig
from shared_autonomy.sppo import (
    SharedPPO,
    SPPOConfig,
    UpdateRejectedWarning,
    UpdateSamples,
    UpdateStats,
    gae,
    update_samples,
)
from shared_autonomy.sppo.engine import Engine
from shared_autonomy.transitions import Source, Transition


def test_gae_three_steps_by_hand() -> None:
    # s_A --(1)--> s_B; at s_B the operator overrides (−16, back to s_B) and gives a direct
    # action s_B --(2)--> s_C, where the episode is truncated. V(A)=.5, V(B)=.4, V(C)=.7.
    rewards = np.array([1.0, -16.0, 2.0])
    values = np.array([0.5, 0.4, 0.4])
    next_values = np.array([0.4, 0.4, 0.7])
    terminated = np.zeros(3, bool)
    truncated = np.array([False, False, True])
    overridden = np.array([False, True, False])
    adv, ret = gae(rewards, values, next_values, terminated, truncated, 0.9, 0.8, overridden)
    # δ2 = 2 + .9·.7 − .4 = 2.23                 A2 = 2.23 (truncated: bootstraps, chain ends)
    # δ1 = −16 + .9·.4 − .4 = −16.04             A1 = −16.04 (branch: its own δ)
    # δ0 = 1 + .9·.4 − .5 = 0.86                 A0 = 0.86 + .72·A2 = 2.4656 (skips the branch)
    np.testing.assert_allclose(adv, [2.4656, -16.04, 2.23], atol=1e-12)
    np.testing.assert_allclose(ret, [2.9656, -15.64, 2.63], atol=1e-12)
    # Without the override flag the chain runs through step 1: A0 = .86 + .72·(−16.04 + .72·2.23)
    plain, _ = gae(rewards, values, next_values, terminated, truncated, 0.9, 0.8)
    assert plain[0] == pytest.approx(0.86 + 0.72 * (-16.04 + 0.72 * 2.23))
    # Terminated instead of truncated: no bootstrap on the last step.
    ended, _ = gae(
        rewards,
        values,
        next_values,
        np.array([False, False, True]),
        np.zeros(3, bool),
        0.9,
        0.8,
        overridden,
    )
    assert ended[2] == pytest.approx(2.0 - 0.4)


def constant_value_policy(value: float) -> Policy:
    policy = Policy(47, seed=0)
    with torch.no_grad():
        policy.net.critic[-1].weight.zero_()
        policy.net.critic[-1].bias.fill_(value)
    policy.refresh()
    return policy


def step(obs, mask, probs, action, source, mu, reward, next_obs, lh_step, k, **kw) -> Transition:
    return Transition(
        obs=obs,
        mask=mask,
        probs=probs,
        action=action,
        source=source,
        behaviour_prob=mu,
        r1=kw.get("r1", reward),
        r2=0.0,
        r3=0.0,
        r4=kw.get("r4", 0.0),
        reward=reward,
        next_obs=next_obs,
        terminated=kw.get("terminated", False),
        truncated=kw.get("truncated", False),
        lh_step=lh_step,
        step=k,
    )


def test_advantages_use_the_critic_on_obs_and_next_obs() -> None:
    policy = constant_value_policy(0.5)
    obs = np.zeros(47, np.float32)
    mask = np.ones(4, bool)
    episode = [
        step(obs, mask, np.full(4, 0.25), 0, Source.AUTONOMY, 0.25, 1.0, obs, 0, 0),
        step(obs, mask, np.full(4, 0.25), 1, Source.OVERRIDDEN, 0.25, -16.0, obs, 0, 1),
        step(obs, mask, np.full(4, 0.25), 2, Source.HUMAN, 1.0, 2.0, obs, 0, 2, terminated=True),
    ]
    ppo = SharedPPO(SPPOConfig(gamma=0.9, gae_lambda=0.8))
    adv, _ = ppo.advantages(policy, episode)
    expected, _ = gae(
        np.array([1.0, -16.0, 2.0]),
        np.full(3, 0.5),
        np.full(3, 0.5),
        np.array([False, False, True]),
        np.zeros(3, bool),
        0.9,
        0.8,
        np.array([False, True, False]),
    )
    np.testing.assert_allclose(adv, expected, atol=1e-6)


def test_the_humans_terms_are_credited_to_the_action_they_judged() -> None:
    policy = constant_value_policy(0.5)
    obs = np.zeros(47, np.float32)
    mask = np.ones(4, bool)
    # A rated step (R1 = 1, +8 for the rating), an override (−16), the human's action (R1 = 2).
    episode = [
        replace(
            step(obs, mask, np.full(4, 0.25), 0, Source.AUTONOMY, 0.25, 9.0, obs, 0, 0),
            task_reward=1.0,
        ),
        replace(
            step(obs, mask, np.full(4, 0.25), 1, Source.OVERRIDDEN, 0.25, -16.0, obs, 0, 1),
            task_reward=0.0,
        ),
        replace(
            step(
                obs, mask, np.full(4, 0.25), 2, Source.HUMAN, 1.0, 2.0, obs, 0, 2, terminated=True
            ),
            task_reward=2.0,
        ),
    ]
    flags = (np.array([False, False, True]), np.zeros(3, bool), 0.9, 0.8)
    overridden = np.array([False, True, False])
    task, task_targets = gae(
        np.array([1.0, 0.0, 2.0]), np.full(3, 0.5), np.full(3, 0.5), *flags, overridden
    )
    immediate = SharedPPO(SPPOConfig(gamma=0.9, gae_lambda=0.8))
    adv, targets = immediate.advantages(policy, episode)
    np.testing.assert_allclose(adv, task + np.array([8.0, -16.0, 0.0]), atol=1e-6)
    np.testing.assert_allclose(targets, task_targets, atol=1e-6)  # the critic learns the task
    whole = SharedPPO(SPPOConfig(gamma=0.9, gae_lambda=0.8, human_credit="gae"))
    expected, _ = gae(
        np.array([9.0, -16.0, 2.0]), np.full(3, 0.5), np.full(3, 0.5), *flags, overridden
    )
    np.testing.assert_allclose(whole.advantages(policy, episode)[0], expected, atol=1e-6)


def test_the_pass_that_overshoots_target_kl_is_scaled_back_within_it() -> None:
    policy = Policy(47, seed=0)
    start_obs, info = FellerBuncherEnv().reset(seed=0)
    bad = Action(int(np.argmax(policy.probabilities(start_obs, info["action_mask"]))))
    good = Action.F if bad != Action.F else Action.L
    episode = override_episode(policy, 0, bad, good)
    hasty = SPPOConfig(seed=0, learning_rate=0.02, target_kl=0.01)
    free = SharedPPO(replace(hasty, kl_backtrack=False)).update(
        policy.copy(), SharedRolloutBuffer(), episode
    )
    held = SharedPPO(hasty).update(policy.copy(), SharedRolloutBuffer(), episode)
    assert free.stop_reason == held.stop_reason == "target_kl"
    assert free.approx_kl > 0.01  # one pass alone overshoots
    assert 0 < held.approx_kl <= 0.01


@pytest.mark.parametrize(
    "config",
    [PolicyConfig(), PolicyConfig(actor_hidden=(16, 8), critic_hidden=(32,), activation="relu")],
)
def test_engine_gradient_equals_torch_autograd(config: PolicyConfig) -> None:
    policy = Policy(47, config, seed=1)
    rng = np.random.default_rng(0)
    n = 7
    obs = rng.random((n, 47)).astype(np.float32)
    mask = np.ones((n, 4), bool)
    mask[:3, 3] = False
    mask[5, 0] = False
    action = np.array([0, 1, 2, 0, 3, 1, 2])
    batch = UpdateSamples(
        obs=obs,
        mask_add=np.where(mask, 0.0, -1e30).astype(np.float32),
        action=action,
        advantage=rng.normal(size=n).astype(np.float32),
        anchor=rng.uniform(0.2, 1, n).astype(np.float32),
        weight=rng.uniform(0.5, 1, n).astype(np.float32),
        target=rng.normal(size=n).astype(np.float32),
        # Sample 4 is an overridden one (no value regression on it); 1, 3 and 5 are re-used
        # ones weighted by their priority.
        value_weight=np.array([1, 0.5, 1, 0.8, 0, 0.3, 1], dtype=np.float32),
    )
    cfg = SPPOConfig(entropy_coef=0.05, value_coef=0.7, clip_range=0.2)
    engine = Engine(policy, cfg)
    terms, _ = engine.evaluate(batch)
    engine.gradient(batch, np.arange(n))

    o, m = torch.from_numpy(obs), torch.from_numpy(mask)
    logp = policy.torch_log_probs(o, m)
    ratio = logp[torch.arange(n), torch.from_numpy(action)].exp() / torch.from_numpy(batch.anchor)
    adv, w = torch.from_numpy(batch.advantage), torch.from_numpy(batch.weight)
    surrogate = torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv)
    entropy = -(logp.exp() * logp.masked_fill(~m, 0.0)).sum(1)
    value = policy.torch_values(o)
    loss = (
        -(w * surrogate).mean()
        + 0.7
        * (
            ((value - torch.from_numpy(batch.target)) ** 2) * torch.from_numpy(batch.value_weight)
        ).mean()
        - 0.05 * entropy.mean()
    )
    loss.backward()
    assert terms.total == pytest.approx(loss.item(), rel=1e-5)
    engine.theta[:] = engine.grad  # read the flat gradient back through the weight layout
    grads = policy.copy()
    engine.policy = grads
    engine.write_back()
    for (name, p), (_, g) in zip(
        policy.net.named_parameters(), grads.net.named_parameters(), strict=True
    ):
        np.testing.assert_allclose(g.detach().numpy(), p.grad.numpy(), atol=1e-6, err_msg=name)


def override_episode(policy: Policy, episode: int, bad: Action, good: Action) -> list[Transition]:
    """At the start state the scripted operator overrides ``bad`` (R4 = 1, c4 = 16) and gives
    ``good`` directly, which it rates +1 (R3, c3 = 8); the rest of the episode is the
    scripted autonomy, earning the task reward R1 only."""
    env = FellerBuncherEnv()
    obs, info = env.reset(seed=0)
    mask = info["action_mask"]
    probs = policy.probabilities(obs, mask)
    out = [
        step(
            obs,
            mask,
            probs,
            int(bad),
            Source.OVERRIDDEN,
            float(probs[bad]),
            -16.0,
            obs,
            episode,
            0,
            r1=0.0,
            r4=1.0,
        )
    ]
    next_obs, r1, *_ = env.step(good)
    out.append(
        step(
            obs,
            mask,
            probs,
            int(good),
            Source.HUMAN,
            1.0,
            float(r1) + 8.0,
            next_obs,
            episode,
            1,
            r1=float(r1),
        )
    )
    obs = next_obs
    for k in range(2, 12):
        mask = env.action_masks()
        probs = policy.probabilities(obs, mask)
        action = int(greedy_actions(env.tables, env.state)[0])
        next_obs, r1, terminated, _truncated, _ = env.step(action)
        out.append(
            step(
                obs,
                mask,
                probs,
                action,
                Source.AUTONOMY,
                float(probs[action]),
                float(r1),
                next_obs,
                episode,
                k,
                r1=float(r1),
                terminated=terminated,
                truncated=k == 11,
            )
        )
        obs = next_obs
    return out


def test_overrides_lower_and_direct_actions_raise_probabilities() -> None:
    policy = Policy(47, seed=0)
    start_obs, info = FellerBuncherEnv().reset(seed=0)
    mask = info["action_mask"]
    before = policy.probabilities(start_obs, mask)
    bad = Action(int(np.argmax(before)))
    good = Action.F if bad != Action.F else Action.L
    ppo = SharedPPO(SPPOConfig(seed=0))
    buffer = SharedRolloutBuffer()
    for episode in range(6):
        stats = ppo.update(policy, buffer, override_episode(policy, episode, bad, good))
        assert stats.accepted and 1 <= stats.epochs <= ppo.config.max_epochs
        assert stats.n_reused == 2 * episode  # the override and the human action stay
    after = policy.probabilities(start_obs, mask)
    assert after[bad] < before[bad] - 0.05
    assert after[good] > before[good] + 0.05
    # The overridden action ends least likely. (Which of the other two leads is decided by
    # the autonomy steps elsewhere in the episode, through the shared network: L and R were
    # within 0.001 of each other when every retained sample counted fully.)
    assert int(np.argmin(np.where(mask, after, np.inf))) == bad


def test_a_fresh_choice_of_the_person_is_anchored_on_the_current_policy() -> None:
    policy = Policy(47, seed=0)
    obs = np.zeros(47, np.float32)
    mask = np.ones(4, bool)
    probs = policy.probabilities(obs, mask)
    episode = [
        step(obs, mask, probs, 0, Source.OVERRIDDEN, float(probs[0]), -16.0, obs, 0, 0),
        step(obs, mask, probs, 1, Source.HUMAN, 1.0, 1.0, obs, 0, 1),
        step(obs, mask, probs, 2, Source.AUTONOMY, float(probs[2]), 1.0, obs, 0, 2),
    ]
    adv = np.array([-1.0, 1.0, 0.5])
    ours = update_samples(SPPOConfig(), policy, episode, adv, adv, [])
    np.testing.assert_allclose(ours.anchor, [probs[0], probs[1], probs[2]], rtol=1e-6)
    stored = update_samples(
        SPPOConfig(human_choice_anchor="behaviour"), policy, episode, adv, adv, []
    )
    np.testing.assert_allclose(stored.anchor, [probs[0], 1.0, probs[2]], rtol=1e-6)
    with pytest.raises(ConfigError, match="human_choice_anchor"):
        SPPOConfig(human_choice_anchor="human")


def test_reused_samples_are_importance_corrected_and_priority_weighted() -> None:
    policy = Policy(47, seed=0)
    obs = np.zeros(47, np.float32)
    mask = np.ones(4, bool)
    probs = policy.probabilities(obs, mask)
    buffer = SharedRolloutBuffer()
    buffer.add(step(obs, mask, probs, 1, Source.HUMAN, 1.0, 1.0, obs, 0, 0))
    rated = step(obs, mask, probs, 2, Source.SHFT, 0.01, 1.0, obs, 0, 1)
    buffer.add(replace(rated, rating=1))
    buffer.commit([3.0, 4.0])
    ppo = SharedPPO(SPPOConfig(human_choice_anchor="behaviour"))
    u = buffer.priority_weights()
    np.testing.assert_allclose(u, [1.0, 0.3**0.6])  # expert action 1.0, +1 rating 0.3
    batch = update_samples(ppo.config, policy, [], np.zeros(0), np.zeros(0), buffer.retained, u)
    np.testing.assert_allclose(batch.anchor, [probs[1], probs[2]], rtol=1e-6)
    # human: w = π_old/1; SHFT with μ = 0.01 < π_old: truncated at c̄ = 1; times u
    np.testing.assert_allclose(batch.weight, [probs[1], 0.3**0.6], rtol=1e-6)
    # The default anchors the person's own choice on π_old with weight 1 (times u).
    default = update_samples(SPPOConfig(), policy, [], np.zeros(0), np.zeros(0), buffer.retained, u)
    np.testing.assert_allclose(default.weight, [1.0, 0.3**0.6], rtol=1e-6)
    np.testing.assert_allclose(batch.value_weight, u, rtol=1e-6)
    value = float(policy.value(obs))
    expected = np.array([3.0 - value, 4.0 - value])
    np.testing.assert_allclose(batch.advantage, expected / np.sqrt(np.mean(expected**2)), rtol=1e-5)
    # Without priority weights (α = 0): the truncated weights alone, bit for bit.
    flat = update_samples(
        ppo.config, policy, [], np.zeros(0), np.zeros(0), buffer.retained, np.ones(2)
    )
    plain = update_samples(ppo.config, policy, [], np.zeros(0), np.zeros(0), buffer.retained)
    np.testing.assert_array_equal(flat.weight, plain.weight)
    np.testing.assert_array_equal(plain.value_weight, [1.0, 1.0])


def _reuse_two_expert_actions(
    config: BufferConfig, priorities: tuple[float, float]
) -> tuple[Policy, tuple[float, float]]:
    """An update on two retained expert actions (L at the start state s0, R at the state
    s1 after F) with the given base priorities; returns the policy and each action's gain
    in log-probability at its state."""
    env = FellerBuncherEnv()
    s0, info = env.reset(seed=0)
    m0 = info["action_mask"]
    s1, *_ = env.step(Action.F)
    m1 = env.action_masks()
    policy = Policy(47, seed=0)
    cases = [(s0, m0, Action.L), (s1, m1, Action.R)]
    before = [float(policy.probabilities(s, m)[a]) for s, m, a in cases]
    buffer = SharedRolloutBuffer(config)
    expert = [
        step(s, m, policy.probabilities(s, m), int(a), Source.HUMAN, 1.0, 8.0, s1, 0, k)
        for k, (s, m, a) in enumerate(cases)
    ]
    buffer.commit([5.0, 5.0], expert)
    for item, base in zip(buffer.retained, priorities, strict=True):
        item.base = base
    stats = SharedPPO(SPPOConfig(seed=0)).update(policy, buffer, [])
    assert stats.accepted and stats.n_reused == 2
    gain = [
        math.log(float(policy.probabilities(s, m)[a]) / b)
        for (s, m, a), b in zip(cases, before, strict=True)
    ]
    return policy, (gain[0], gain[1])


def test_a_higher_priority_changes_the_update() -> None:
    """Same samples, same seed; only which of two retained expert actions has the higher
    priority differs. The one weighted more is learnt more; with α = 0 priority does not
    enter the update and the two runs are bit-identical."""
    first, (gain_a, gain_b) = _reuse_two_expert_actions(BufferConfig(), (1.0, 0.2))
    second, (gain_c, gain_d) = _reuse_two_expert_actions(BufferConfig(), (0.2, 1.0))
    assert first.weights_sha256() != second.weights_sha256()
    assert gain_a > gain_c and gain_d > gain_b
    assert gain_a > gain_b and gain_d > gain_c
    flat = BufferConfig(priority_exponent=0.0)
    one, _ = _reuse_two_expert_actions(flat, (1.0, 0.2))
    other, _ = _reuse_two_expert_actions(flat, (0.2, 1.0))
    assert one.weights_sha256() == other.weights_sha256()


def test_nan_in_the_loss_keeps_the_policy_bit_identical() -> None:
    policy = Policy(47, seed=0)
    episode = override_episode(policy, 0, Action.R, Action.F)
    t = episode[3]
    episode[3] = step(
        t.obs, t.mask, t.probs, t.action, t.source, t.behaviour_prob, np.nan, t.next_obs, 0, 3
    )
    before = policy.state_dict()
    obs = np.stack([t.obs for t in episode])
    masks = np.stack([t.mask for t in episode])
    probs_before = policy.probabilities(obs, masks)
    buffer = SharedRolloutBuffer()
    with pytest.warns(UpdateRejectedWarning, match="non-finite loss"):
        stats = SharedPPO().update(policy, buffer, episode)
    assert not stats.accepted and stats.stop_reason == "non-finite loss"
    for name, tensor in policy.state_dict().items():
        assert torch.equal(tensor, before[name]), name
    np.testing.assert_array_equal(policy.probabilities(obs, masks), probs_before)


def test_nan_midway_rolls_back_every_step(monkeypatch: pytest.MonkeyPatch) -> None:
    policy = Policy(47, seed=0)
    episode = override_episode(policy, 0, Action.R, Action.F)
    digest = policy.weights_sha256()
    calls = {"n": 0}
    original = Engine.epoch

    def poisoned(self: Engine, batch: UpdateSamples, order: np.ndarray) -> tuple[int, bool, float]:
        result = original(self, batch, order)
        calls["n"] += 1
        if calls["n"] == 2:  # after two passes of Adam steps have moved the flat parameters
            self.theta[0] = np.nan
        return result

    monkeypatch.setattr(Engine, "epoch", poisoned)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        stats = SharedPPO(SPPOConfig(target_kl=math.inf, plateau_tol=0.0)).update(
            policy, SharedRolloutBuffer(), episode
        )
    assert calls["n"] == 2
    assert not stats.accepted and stats.stop_reason == "non-finite parameter"
    assert any(issubclass(w.category, UpdateRejectedWarning) for w in caught)
    assert policy.weights_sha256() == digest


def test_a_non_finite_gradient_stops_the_pass_before_its_step() -> None:
    """Inside the compiled pass: the step whose gradient is not finite is not taken, and
    the update is rejected with the policy unchanged."""
    policy = Policy(47, seed=0)
    episode = override_episode(policy, 0, Action.R, Action.F)
    ppo = SharedPPO()
    adv, targets = ppo.advantages(policy, episode)
    batch = update_samples(ppo.config, policy, episode, adv, targets, [])
    batch.obs[7, 0] = np.inf  # the second minibatch (samples 5..9) meets it
    engine = Engine(policy, ppo.config)
    theta = engine.theta.copy()
    steps, ok, _ = engine.epoch(batch, np.arange(batch.size))
    assert (steps, ok) == (1, False)
    assert engine.step_count == 1
    assert not np.array_equal(engine.theta, theta)  # the first step was taken
    digest = policy.weights_sha256()
    with pytest.warns(UpdateRejectedWarning, match="non-finite"):
        stats = ppo.update(policy, SharedRolloutBuffer(), _poison_obs(episode, 7))
    assert not stats.accepted
    assert policy.weights_sha256() == digest


def test_a_zero_input_is_skipped_only_where_that_is_exact() -> None:
    """The compiled pass skips the terms of zero inputs (most of an observation), but not
    when a weight is not finite: 0 · inf is NaN, and the step must be refused as a
    sample-by-sample pass would refuse it."""
    policy = Policy(47, seed=0)
    episode = override_episode(policy, 0, Action.R, Action.F)
    ppo = SharedPPO()
    adv, targets = ppo.advantages(policy, episode)
    batch = update_samples(ppo.config, policy, episode, adv, targets, [])
    batch.obs[:, 5] = 0.0
    finite = Engine(policy, ppo.config)
    assert finite.epoch(batch, np.arange(batch.size))[:2] == (3, True)
    poisoned = Engine(policy, ppo.config)
    poisoned.weight(poisoned.actor[0])[5, 0] = np.inf
    assert poisoned.epoch(batch, np.arange(batch.size))[:2] == (0, False)


def _poison_obs(episode: list[Transition], k: int) -> list[Transition]:
    t = episode[k]
    obs = np.array(t.obs, copy=True)
    obs[0] = np.inf
    return [*episode[:k], replace(t, obs=obs), *episode[k + 1 :]]


def test_config_and_input_errors() -> None:
    with pytest.raises(ConfigError, match="minibatch_size"):
        SPPOConfig(minibatch_size=0)
    with pytest.raises(ConfigError, match="human_credit = later"):
        SPPOConfig(human_credit="later")
    policy = Policy(47, seed=0)
    obs = np.zeros(47, np.float32)
    bad = step(obs, np.ones(4, bool), np.full(4, 0.25), 0, Source.AUTONOMY, 1.5, 0.0, obs, 0, 0)
    with pytest.raises(ConfigError, match="behaviour_prob"):
        SharedPPO().update(policy, SharedRolloutBuffer(), [bad])
    masked = step(
        obs,
        np.array([False, True, True, True]),
        np.full(4, 0.25),
        0,
        Source.AUTONOMY,
        0.5,
        0.0,
        obs,
        0,
        0,
    )
    with pytest.raises(ConfigError, match="mask forbids"):
        SharedPPO().update(policy, SharedRolloutBuffer(), [masked])


def test_update_stats_and_buffer_after_update() -> None:
    policy = Policy(47, seed=0)
    buffer = SharedRolloutBuffer()
    for t in override_episode(policy, 0, Action.R, Action.F):
        buffer.add(t)
    stats = SharedPPO().update(policy, buffer)
    assert stats.accepted and stats.n_fresh == 12 and stats.n_reused == 0
    assert stats.stop_reason in {"target_kl", "plateau", "max_epochs"}
    assert stats.gradient_steps == stats.epochs * 3  # ceil(12 / 5) minibatches per epoch
    assert 0.0 <= stats.clip_fraction <= 1.0 and stats.duration_s > 0
    assert set(stats.as_dict()) >= {"epochs", "approx_kl", "policy_loss", "value_loss"}
    assert buffer.episode == [] and len(buffer.retained) == 2


def _update(**settings: object) -> UpdateStats:
    policy = Policy(47, seed=0)
    buffer = SharedRolloutBuffer()
    for t in override_episode(policy, 0, Action.R, Action.F):
        buffer.add(t)
    return SharedPPO(SPPOConfig(**settings)).update(policy, buffer)  # type: ignore[arg-type]


def test_each_stop_rule_ends_the_update_where_it_says() -> None:
    """The stop reason was only checked to be one of the three: an update that never stopped
    on a loss plateau (6 in 20 of a small study's updates do) passed every test."""
    # Any pass that does not halve the loss is a plateau at tolerance 0.5: it stops after one.
    flat = _update(plateau_tol=0.5)
    assert (flat.stop_reason, flat.epochs) == ("plateau", 1)
    # Without the plateau rule and the KL stop, the epoch cap ends it.
    capped = _update(plateau_tol=0.0, max_epochs=4)
    assert (capped.stop_reason, capped.epochs) == ("max_epochs", 4)
    # A KL stop below any pass's KL ends it after the first pass (backtracked within it).
    tight = _update(plateau_tol=0.0, target_kl=1e-12)
    assert (tight.stop_reason, tight.epochs) == ("target_kl", 1) and tight.approx_kl <= 1e-12


def test_the_clip_fraction_counts_the_samples_the_clip_cut_off() -> None:
    """It was only checked to lie in [0, 1]: a fraction never summed up (always 0) passed."""
    assert _update(clip_range=0.999, max_epochs=1).clip_fraction == 0.0  # one pass: none cut
    tight = _update(clip_range=1e-9, plateau_tol=0.0, max_epochs=4)
    # After the first step every ratio has moved off 1 by more than 1e-9: most samples cut.
    assert 0.5 < tight.clip_fraction < 1.0


def test_a_nan_behaviour_probability_rejects_one_update_and_is_not_kept() -> None:
    """Kept in the buffer, a NaN μ made every later update non-finite until it aged out (four
    updates for a −1 rating); ±inf passed the check (a weight of 0, or a ratio of 1e11)."""
    policy = Policy(47, seed=0)
    episode = override_episode(policy, 0, Action.R, Action.F)
    t = episode[0]
    episode[0] = replace(t, behaviour_prob=float("nan"))
    buffer = SharedRolloutBuffer()
    sppo = SharedPPO()
    with pytest.warns(UpdateRejectedWarning, match="non-finite loss"):
        assert not sppo.update(policy, buffer, episode).accepted
    assert all(math.isfinite(r.transition.behaviour_prob) for r in buffer.retained)
    assert sppo.update(policy, buffer, override_episode(policy, 1, Action.R, Action.F)).accepted
    for bad in (math.inf, -math.inf):
        broken = [replace(t, behaviour_prob=bad), *episode[1:]]
        with pytest.raises(ConfigError, match=f"behaviour_prob = {bad}; it must be in"):
            sppo.update(policy, SharedRolloutBuffer(), broken)


@pytest.mark.parametrize("seed", [-1, 1.5, 2**63])
def test_a_bad_shuffling_seed_is_refused_when_made(seed: object) -> None:
    with pytest.raises(ConfigError, match=r"SPPOConfig\.seed = .* must be an integer in 0\.\."):
        SPPOConfig(seed=seed)  # type: ignore[arg-type]
