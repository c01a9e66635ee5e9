"""The masked actor-critic: numpy path vs torch, masks, checkpoints, SB3 loading."""

from __future__ import annotations

import copy
import json
import pickle
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from shared_autonomy.env import FellerBuncherEnv
from shared_autonomy.errors import ConfigError, InvalidActionError
from shared_autonomy.policy import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    CheckpointError,
    Policy,
    PolicyConfig,
    load_base_policy,
    masked_log_softmax,
)
from shared_autonomy.policy.archive import read_archive, write_archive
from shared_autonomy.policy.checkpoint import policy_parts


def random_batch(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, size=(n, 47)).astype(np.float32)
    mask = rng.random((n, 4)) < 0.7
    mask[np.arange(n), rng.integers(0, 4, n)] = True  # at least one permissible action
    return obs, mask


@pytest.mark.parametrize(
    "config",
    [PolicyConfig(), PolicyConfig(actor_hidden=(32, 16, 8), activation="relu", temperature=1.0)],
)
def test_numpy_path_equals_torch(config: PolicyConfig) -> None:
    policy = Policy(47, config, seed=3)
    obs, mask = random_batch(256)
    # At the weights a policy has (initialisation here; the shipped π0 below), the float64
    # numpy paths match the float32 torch forward within 1e-6.
    with torch.no_grad():
        expected = policy.torch_log_probs(torch.from_numpy(obs), torch.from_numpy(mask)).exp()
    single = np.stack([policy.probabilities(o, m) for o, m in zip(obs, mask, strict=True)])
    for got in (policy.probabilities(obs, mask), single):
        assert got.dtype == np.float64 and got.shape == (256, 4)
        np.testing.assert_allclose(got, expected.numpy(), atol=1e-6, rtol=0)

    # Larger weights, so the comparison is not near uniform. float32 rounding in torch itself
    # then reaches ~1e-6 (it depends on the CPU's kernels), so the reference is the same torch
    # module in float64: the numpy paths compute the same function to ~1e-12.
    with torch.no_grad():
        for p in policy.net.parameters():
            p.mul_(8.0)
    policy.refresh()
    net64 = copy.deepcopy(policy.net).double()
    obs64, mask_t = torch.from_numpy(obs).double(), torch.from_numpy(mask)
    with torch.no_grad():
        expected = masked_log_softmax(net64.actor(obs64), mask_t, config.temperature).exp()
        values = net64.critic(obs64).squeeze(-1)
    got = policy.probabilities(obs, mask)
    np.testing.assert_allclose(got, expected.numpy(), atol=1e-12, rtol=0)
    np.testing.assert_allclose(policy.value(obs), values.numpy(), atol=1e-9, rtol=1e-12)
    # The per-step path (one state, one compiled call) matches torch on every row.
    single = np.stack([policy.probabilities(o, m) for o, m in zip(obs, mask, strict=True)])
    np.testing.assert_allclose(single, expected.numpy(), atol=1e-12, rtol=0)
    assert np.all(single[~mask] == 0.0) and np.allclose(single.sum(axis=1), 1.0, atol=1e-12)
    assert policy.value(obs[7]) == pytest.approx(float(values[7]), rel=1e-12, abs=1e-9)
    # ... and so the float32 forward, within float32's own rounding.
    with torch.no_grad():
        expected32 = policy.torch_log_probs(torch.from_numpy(obs), mask_t).exp()
    np.testing.assert_allclose(got, expected32.numpy(), atol=1e-5, rtol=0)


def test_the_shipped_base_policy_matches_torch_within_1e_6() -> None:
    policy = load_base_policy()
    env = FellerBuncherEnv(encoder=policy.encoder_name, layout=policy.layout_name)
    rows, masks = [], []
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        rows.append(obs)
        masks.append(env.action_masks())
        action = int(rng.choice(np.flatnonzero(masks[-1])))
        obs, _, done, truncated, _ = env.step(action)
        if done or truncated:
            obs, _ = env.reset()
    obs_b, mask_b = np.stack(rows), np.stack(masks)
    with torch.no_grad():
        expected = policy.torch_log_probs(torch.from_numpy(obs_b), torch.from_numpy(mask_b)).exp()
    np.testing.assert_allclose(policy.probabilities(obs_b, mask_b), expected.numpy(), atol=1e-6)
    single = np.stack([policy.probabilities(o, m) for o, m in zip(obs_b, mask_b, strict=True)])
    np.testing.assert_allclose(single, expected.numpy(), atol=1e-6, rtol=0)


def test_masked_actions_get_exactly_zero() -> None:
    policy = Policy(47, seed=0)
    with torch.no_grad():
        policy.net.actor[-1].bias.copy_(torch.tensor([0.0, 0.0, 0.0, 500.0]))  # huge on B
    policy.refresh()
    obs, mask = random_batch(500, seed=1)
    probs = policy.probabilities(obs, mask)
    assert np.all(probs[~mask] == 0.0)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-12)
    single = np.stack([policy.probabilities(o, m) for o, m in zip(obs, mask, strict=True)])
    assert np.all(single[~mask] == 0.0) and np.all(np.isfinite(single))
    np.testing.assert_allclose(single, probs, atol=1e-12)
    log_probs = policy.torch_log_probs(torch.from_numpy(obs), torch.from_numpy(mask))
    assert torch.all(torch.isneginf(log_probs[torch.from_numpy(~mask)]))


def test_temperature_is_applied() -> None:
    policy = Policy(47, PolicyConfig(temperature=5.0), seed=0)
    obs, mask = random_batch(1)
    mask[:] = True
    logits = policy.logits(obs)[0]
    expected = np.exp(logits / 5.0) / np.exp(logits / 5.0).sum()
    np.testing.assert_allclose(policy.probabilities(obs, mask)[0], expected, atol=1e-12)


def test_all_masked_row_is_refused() -> None:
    policy = Policy(47, seed=0)
    with pytest.raises(InvalidActionError, match="every action masked"):
        policy.probabilities(np.zeros(47, np.float32), np.zeros(4, bool))


def test_one_state_shapes_are_checked() -> None:
    # The compiled one-state path reads raw memory, so shapes are checked before it runs.
    policy = Policy(47, seed=0)
    with pytest.raises(ConfigError, match=r"obs has shape \(46,\); this policy reads \(47,\)"):
        policy.probabilities(np.zeros(46, np.float32), np.ones(4, bool))
    with pytest.raises(ConfigError, match=r"mask has shape \(5,\); expected \(4,\)"):
        policy.probabilities(np.zeros(47, np.float32), np.ones(5, bool))


def test_batch_shapes_are_checked() -> None:
    """A policy of another layout met a numpy matmul error in the batched path."""
    policy = Policy(47, seed=0)
    with pytest.raises(ConfigError, match=r"obs has shape \(3, 28\).*reads a batch \(N, 47\)"):
        policy.probabilities(np.zeros((3, 28), np.float32), np.ones((3, 4), bool))
    with pytest.raises(ConfigError, match=r"mask \(2, 4\)"):
        policy.probabilities(np.zeros((3, 47), np.float32), np.ones((2, 4), bool))


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ConfigError, match="temperature"):
        PolicyConfig(temperature=0.0)
    with pytest.raises(ConfigError, match="activation"):
        PolicyConfig(activation="gelu")


def test_checkpoint_round_trip(tmp_path) -> None:
    policy = Policy(47, PolicyConfig(critic_hidden=(32,)), encoder_name="paper", seed=5)
    path = policy.save(tmp_path / "pi0.pt", metadata={"seed": 5})
    loaded = Policy.load(path)
    assert loaded.config == policy.config
    assert (loaded.encoder_name, loaded.layout_name, loaded.metadata["seed"]) == (
        "paper",
        "paper",
        5,
    )
    assert loaded.weights_sha256() == policy.weights_sha256()
    obs, mask = random_batch(20)
    np.testing.assert_array_equal(loaded.probabilities(obs, mask), policy.probabilities(obs, mask))
    # to_bytes is exactly the file save writes (what the study's checkpoint table stores).
    assert policy.to_bytes(metadata={"seed": 5}) == path.read_bytes()


def _torch_payload(policy: Policy) -> dict:
    """The checkpoint as format 1 wrote it: a torch.save dictionary."""
    state = policy.state_dict()
    header, _ = policy_parts(policy)
    return {**header, "format_version": 1, "weights": state}


def test_checkpoint_hash_and_version_failures(tmp_path) -> None:
    path = Policy(47, seed=0).save(tmp_path / "pi0.pt")
    header, arrays = read_archive(path.read_bytes(), "test")
    arrays["actor.0.weight"][0, 0] += 1.0
    (tmp_path / "edited.pt").write_bytes(write_archive(header, arrays))
    with pytest.raises(CheckpointError, match="integrity"):
        Policy.load(tmp_path / "edited.pt")
    header, arrays = read_archive(path.read_bytes(), "test")
    header["format_version"] = CHECKPOINT_VERSION + 1
    (tmp_path / "future.pt").write_bytes(write_archive(header, arrays))
    with pytest.raises(CheckpointError, match="format_version"):
        Policy.load(tmp_path / "future.pt")
    for field, value in (("config.temperature", 1.0), ("config.activation", "relu"),
                         ("layout", "lab"), ("obs_dim", "abc")):  # fmt: skip
        header, arrays = read_archive(path.read_bytes(), "test")
        *parents, key = field.split(".")
        (header[parents[0]] if parents else header)[key] = value
        (tmp_path / "edited.pt").write_bytes(write_archive(header, arrays))
        with pytest.raises(CheckpointError, match=r"architecture fields .* corrupt or was edited"):
            Policy.load(tmp_path / "edited.pt")  # loaded silently, computing something else
    header, arrays = read_archive(path.read_bytes(), "test")
    header["metadata"] = [1, 2]
    (tmp_path / "edited.pt").write_bytes(write_archive(header, arrays))
    with pytest.raises(CheckpointError, match=r"field 'metadata' = \[1, 2\] must be an object"):
        Policy.load(tmp_path / "edited.pt")
    header["metadata"] = {"note": "edited"}  # free notes stay editable
    (tmp_path / "edited.pt").write_bytes(write_archive(header, arrays))
    assert Policy.load(tmp_path / "edited.pt").metadata == {"note": "edited"}
    damaged = bytearray(Policy(47, seed=0).to_bytes())
    entry = damaged.rfind(b"PK\x01\x02")  # the last central-directory entry
    damaged[entry + 6] = 0xEB  # its "version needed to extract": zipfile raises NotImplemented
    (tmp_path / "damaged.pt").write_bytes(bytes(damaged))
    with pytest.raises(CheckpointError):
        Policy.load(tmp_path / "damaged.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"not a shared-autonomy checkpoint \(not a zip"):
        Policy.load(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        Policy.load(tmp_path / "missing.pt")


def test_a_checkpoint_holds_arrays_and_a_json_header_only(tmp_path) -> None:
    policy = Policy(47, seed=2)
    path = policy.save(tmp_path / "pi0.pt", metadata={"seed": 2})
    with np.load(path, allow_pickle=False) as archive:
        assert all(archive[name].dtype != object for name in archive.files)
        header = json.loads(bytes(archive["__header__"]).decode())
    assert header["format"] == CHECKPOINT_FORMAT and header["format_version"] == 2
    assert header["sha256"] == policy.weights_sha256() and header["metadata"] == {"seed": 2}


@pytest.mark.parametrize(
    "members",
    [
        [],
        [("a.npy", b"")],
        [("__header__.npy", b"{}"), ("w.npy", bytes(range(256)) * 300), ("größe.npy", b"1")],
    ],
)
def test_the_archives_zip_is_the_one_zipfile_writes(members: list[tuple[str, bytes]]) -> None:
    """The hand-assembled stored zip, byte for byte what the standard library writes for
    the same members (``writestr``, ``ZIP_STORED``, dated 1980-01-01), and read back by it."""
    import io
    import zipfile

    from shared_autonomy.policy.archive import stored_zip

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, data in members:
            archive.writestr(zipfile.ZipInfo(name, (1980, 1, 1, 0, 0, 0)), data)
    written = stored_zip(members)
    assert written == buffer.getvalue()
    with zipfile.ZipFile(io.BytesIO(written)) as archive:
        assert archive.testzip() is None
        assert [(i.filename, archive.read(i)) for i in archive.infolist()] == members


def test_a_pickle_in_place_of_a_checkpoint_is_refused_unread(tmp_path) -> None:
    written = tmp_path / "written.txt"
    (tmp_path / "evil.pt").write_bytes(pickle.dumps(_WritesOnUnpickle(str(written))))
    with pytest.raises(CheckpointError, match="pickle, which is never loaded"):
        Policy.load(tmp_path / "evil.pt")
    assert not written.exists()


class _WritesOnUnpickle:
    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return (Path.write_text, (Path(self.path), "ran"))  # type: ignore[return-value]


def test_format_1_torch_checkpoints_still_load(tmp_path) -> None:
    # Format 1 (torch.save, read with weights_only=True) is what the shipped files and the
    # policies pre-trained by earlier versions are.
    policy = Policy(47, PolicyConfig(activation="relu"), seed=4)
    torch.save(_torch_payload(policy), tmp_path / "v1.pt")
    loaded = Policy.load(tmp_path / "v1.pt")
    assert loaded.config == policy.config and loaded.weights_sha256() == policy.weights_sha256()
    payload = _torch_payload(policy)
    payload["weights"]["actor.0.weight"][0, 0] += 1.0
    torch.save(payload, tmp_path / "edited.pt")
    with pytest.raises(CheckpointError, match="integrity"):
        Policy.load(tmp_path / "edited.pt")


def test_the_shipped_policy_resaves_to_the_same_numbers(tmp_path) -> None:
    shipped = load_base_policy()
    again = Policy.load(shipped.save(tmp_path / "pi0.pt"))
    assert again.weights_sha256() == shipped.weights_sha256()
    assert again.metadata == shipped.metadata
    obs, mask = random_batch(32)
    obs = np.pad(obs, ((0, 0), (0, 4)))
    np.testing.assert_array_equal(again.probabilities(obs, mask), shipped.probabilities(obs, mask))


def test_copy_is_independent() -> None:
    policy = Policy(47, seed=0)
    other = policy.copy()
    with torch.no_grad():
        other.net.actor[0].weight.add_(1.0)
    other.refresh()
    obs, mask = random_batch(4)
    assert not np.allclose(policy.probabilities(obs, mask), other.probabilities(obs, mask))


def test_damaged_and_foreign_checkpoints_are_named_with_a_fix(tmp_path: Path) -> None:
    """Each refusal names the file and says what to do (a folder read "does not exist", a
    format-1 file without weights was a KeyError traceback, a NaN policy loaded and failed at
    its first decision, blaming its mask)."""
    good = Policy(47, seed=0)
    data = good.to_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    torch.save(good.state_dict(), tmp_path / "state_dict.pt")
    torch.save({"format": "shared-autonomy-policy", "format_version": 1}, tmp_path / "v1.pt")
    (tmp_path / "folder.pt").mkdir()
    broken = good.copy()
    with torch.no_grad():
        next(broken.net.parameters())[0, 0] = float("nan")
    broken.save(tmp_path / "nan.pt")
    cases = {
        "cut.pt": r"'.*cut\.pt' is not readable .* damaged .* restore it",
        "state_dict.pt": r"is not a shared-autonomy-policy archive .*: re-create it with",
        "v1.pt": r"field 'weights' must map parameter names to tensors, it is NoneType",
        "folder.pt": r"is a folder: give the checkpoint file in it",
        "nan.pt": r"'.*nan\.pt' holds weights that are NaN or infinite",
    }
    for name, message in cases.items():
        with pytest.raises(CheckpointError, match=message):
            Policy.load(tmp_path / name)


def test_a_checkpoint_is_read_once_and_handed_out_as_copies(tmp_path: Path) -> None:
    """Every run of a study starts from the same π0: it is read once per process, each caller
    gets its own copy, and a file rewritten since is read again."""
    from shared_autonomy.policy.shipped import load_cached

    path = Policy(47, seed=0).save(tmp_path / "pi0.pt")
    first, second = load_cached(path), load_cached(path)
    assert first is not second and first.weights_sha256() == second.weights_sha256()
    with torch.no_grad():
        first.net.actor[0].weight.add_(1.0)
    assert load_cached(path).weights_sha256() == second.weights_sha256()  # the read is intact
    other = Policy(47, seed=1)
    other.save(path)
    assert load_cached(path).weights_sha256() == other.weights_sha256()


def test_shipped_base_policies_load() -> None:
    suboptimal = load_base_policy("paper", "suboptimal")
    assert (suboptimal.encoder_name, suboptimal.layout_name, suboptimal.obs_dim) == (
        "rich",
        "paper",
        51,
    )
    assert suboptimal.metadata["greedy_success"] is True
    solved = load_base_policy("paper", "solved")
    assert (solved.encoder_name, solved.layout_name, solved.obs_dim) == ("paper", "paper", 47)
    assert solved.metadata["reached_target"] is True
    with pytest.raises(ConfigError, match="no base policy ships"):
        load_base_policy("wide")


@pytest.mark.parametrize("algo", ["PPO", "MaskablePPO"])
def test_from_sb3_reproduces_sb3_probabilities(
    algo: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))  # not an empty /tmp/SB3-<time>
    from shared_autonomy.pretrain import NoopOnInvalidAction

    if algo == "PPO":
        model = sb3.PPO(
            "MlpPolicy",
            NoopOnInvalidAction(FellerBuncherEnv()),
            n_steps=128,
            batch_size=64,
            n_epochs=2,
            seed=0,
            device="cpu",
        )
    else:
        from sb3_contrib import MaskablePPO

        model = MaskablePPO(
            "MlpPolicy",
            FellerBuncherEnv(),
            n_steps=128,
            batch_size=64,
            n_epochs=2,
            seed=0,
            device="cpu",
        )
    model.learn(total_timesteps=256)
    model.save(tmp_path / "model.zip")
    with pytest.raises(CheckpointError, match=r"is a Stable-Baselines3 model, .* Policy\.from_sb3"):
        Policy.load(tmp_path / "model.zip")  # said "it is not an archive", with no way on
    policy = Policy.from_sb3(tmp_path / "model.zip", layout="paper", encoder="paper")
    assert policy.config.temperature == 5.0 and policy.metadata["source"] == f"sb3:{algo}"
    obs, mask = random_batch(64, seed=4)
    obs = np.clip(obs, 0.0, 1.0)
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.from_numpy(obs))
        sb3_probs = dist.distribution.probs.numpy().astype(np.float64)
        sb3_values = model.policy.predict_values(torch.from_numpy(obs)).numpy()[:, 0]
    expected = np.where(mask, sb3_probs, 0.0)
    expected /= expected.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(policy.probabilities(obs, mask), expected, atol=1e-6)
    np.testing.assert_allclose(policy.value(obs), sb3_values, atol=1e-5)


def test_from_sb3_checks_the_action_space() -> None:
    """A model of another action space met a tensor error (Discrete(2)) or loaded as a
    meaningless policy (a continuous Box(4): its Gaussian means taken as the logits)."""
    pytest.importorskip("stable_baselines3")
    from gymnasium import spaces
    from stable_baselines3 import PPO

    class Other(gym.Wrapper):  # type: ignore[type-arg]
        def __init__(self, space: spaces.Space) -> None:  # type: ignore[type-arg]
            super().__init__(FellerBuncherEnv())
            self.action_space = space

    for space in (spaces.Discrete(2), spaces.Box(-1.0, 1.0, (4,))):
        model = PPO("MlpPolicy", Other(space), n_steps=64, device="cpu")
        with pytest.raises(ConfigError, match=r"acts in .*Discrete\(4\) action space"):
            Policy.from_sb3(model, layout="paper", encoder="paper")


def test_from_sb3_checks_the_observation_width() -> None:
    pytest.importorskip("stable_baselines3")
    from sb3_contrib import MaskablePPO

    model = MaskablePPO("MlpPolicy", FellerBuncherEnv(encoder="rich"), n_steps=64, device="cpu")
    with pytest.raises(ConfigError, match="width"):
        Policy.from_sb3(model, layout="paper", encoder="paper")


def test_the_readmes_stable_baselines3_example_runs_as_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The README's block under "Your own policy", run verbatim: a plain PPO needs the
    wrapper, and the model it saves loads as a policy a study takes."""
    pytest.importorskip("stable_baselines3")
    readme = (Path(__file__).parents[1] / "README.md").read_text(encoding="utf-8")
    start = "  import gymnasium as gym\n  from stable_baselines3 import PPO\n"
    code = textwrap.dedent(start + readme.split(start, 1)[1].split("```", 1)[0])
    assert "NoopOnInvalidAction(gym.make(" in code
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))  # not an empty /tmp/SB3-<time>
    exec(compile(code, "README.md", "exec"), {})
    policy = Policy.load(tmp_path / "pi0.pt")
    assert policy.metadata["source"] == "sb3:PPO" and policy.obs_dim == 47
