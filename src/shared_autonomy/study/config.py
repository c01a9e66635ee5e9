"""Settings of a user study (paper §6), as one typed dataclass loadable from TOML.

A study file (every key optional; defaults are the paper's study)::

    [study]
    name = "paper-replication"
    seed = 0
    layout = "paper"                  # shipped name or a layout TOML file
    policy = "base"                   # "base" (the shipped π0 of the layout) or a checkpoint
    experiments = ["EXP-1", "EXP-2", "EXP-3", "EXP-4", "EXP-5"]
    participants = 10
    episodes = 10                     # N_s per experiment; LH step 0 is the warm-up
    lhft = true                       # run the long-horizon updates where the experiment has LHFT
    robot = "grid"                    # or "mujoco": the simulated Jaco arm executes every move

    [sppo]                            # any SPPOConfig field
    learning_rate = 1e-3

    [buffer]                          # any BufferConfig field
    capacity = 75
    base_priority = { override = 1.0, positive_rating = 0.0 }

    [inference]                       # any InferenceConfig field
    beta = -2.0

    [population]                      # any PopulationConfig field
    leniency = [0.2, 0.6]             # ranges as [low, high]
    arc_first_share = 0.5

    [procedure]                       # what real participants are asked besides Table 3
    tlx = true                        # the raw NASA-TLX after each experiment
    comment = true                    # and a free-text comment

    [ros]                             # any RosConfig field (serve --transport ros)
    arrival_timeout_s = 10.0

    [arbitration.blend]               # settings of an arbitration the experiments use, e.g.
    confidence_low = 0.4              # experiments = ["EXP-5", "EXP-5:blend"]

>>> StudyConfig().experiments, StudyConfig().participants, StudyConfig().episodes
(('EXP-1', 'EXP-2', 'EXP-3', 'EXP-4', 'EXP-5'), 10, 10)
"""

from __future__ import annotations

import hashlib
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from shared_autonomy.arbitration.registry import settings_of
from shared_autonomy.buffer import BufferConfig
from shared_autonomy.channels import get_experiment
from shared_autonomy.env.layout import available_layouts, load_layout
from shared_autonomy.errors import ConfigError, SharedAutonomyError
from shared_autonomy.files import read_text
from shared_autonomy.inference import InferenceConfig
from shared_autonomy.operators.population import PopulationConfig
from shared_autonomy.ros.config import RosConfig
from shared_autonomy.settings import check_types
from shared_autonomy.sppo import SPPOConfig
from shared_autonomy.study.procedure import ProcedureConfig

PAPER_EXPERIMENTS = ("EXP-1", "EXP-2", "EXP-3", "EXP-4", "EXP-5")
SEED_LIMIT = 2**63
"""Study seeds lie below this: the database keeps them as signed 64-bit integers."""


@dataclass(frozen=True)
class StudyConfig:
    """One study: layout, base policy, experiments, participants and episodes (paper §6)."""

    name: str = "study"
    seed: int = 0
    """Every random draw of the study derives from it (participants, episodes, updates)."""
    layout: str = "paper"
    policy: str = "base"
    """``base`` (the layout's shipped π0, pre-trained and cached on first use where the layout
    ships none) or the path of a policy checkpoint."""
    experiments: tuple[str, ...] = PAPER_EXPERIMENTS
    participants: int = 10
    """Simulated participants drawn from the seed (paper: 10 people)."""
    episodes: int = 10
    """``N_s``, episodes per experiment (paper: 10; LH step 0 is the warm-up)."""
    lhft: bool = True
    """Run the long-horizon updates (where the experiment enables them)."""
    robot: str = "grid"
    """Robot backend executing every decision: ``grid`` (instant) or ``mujoco`` (the
    simulated Jaco arm, extra ``robot``)."""
    sppo: SPPOConfig = field(default_factory=SPPOConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    population: PopulationConfig = field(default_factory=PopulationConfig)
    procedure: ProcedureConfig = field(default_factory=ProcedureConfig)
    """What real participants are asked besides Table 3 (NASA-TLX, a comment)."""
    ros: RosConfig = field(default_factory=RosConfig)
    """The ROS transport's controller mapping, topics and time limits (``serve --transport
    ros``); not a setting of the study's results."""
    arbitration: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Settings per arbitration name (``blend``, ``hindsight``, ``copilot``, …), for the
    experiments that use it (``EXP-5:blend``); the paper's defaults where absent."""

    def __post_init__(self) -> None:
        if not self.experiments:
            raise ConfigError("study field 'experiments' is empty: name at least one, e.g. EXP-5")
        names = tuple(get_experiment(e).name for e in self.experiments)
        if len(set(names)) != len(names):
            raise ConfigError(f"study field 'experiments' = {list(names)} lists one twice")
        object.__setattr__(self, "experiments", names)
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError(
                f"study field 'name' = {self.name!r} must be a name, e.g. 'pilot' (it names "
                "the study in its database and report)"
            )
        for name, low in (("participants", 1), ("episodes", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"study field '{name}' = {value!r} must be an integer >= {low}")
        if self.robot not in ("grid", "mujoco"):
            raise ConfigError(f"study field 'robot' = {self.robot!r} must be 'grid' or 'mujoco'")
        if self.robot == "mujoco":  # before a database is made: the arm must fit the layout
            from shared_autonomy.robot.poses import CellPoses

            CellPoses(load_layout(self.layout)).check_storage()
        seed = self.seed
        if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < SEED_LIMIT:
            raise ConfigError(
                f"study field 'seed' = {seed!r} must be an integer from 0 to 2**63 - 1 (the "
                "database stores it as a signed 64-bit integer), e.g. 0"
            )
        if self.sppo.seed != SPPOConfig.seed:  # a study file's [sppo] seed is refused on load
            raise ConfigError(
                f"study field 'sppo.seed' = {self.sppo.seed!r} is not a setting of a study: "
                "each run's shuffling seed is derived from the study's 'seed'; set that instead"
            )
        for method, values in self.arbitration.items():
            settings_of(method, values)  # names the method and the setting that is wrong

    def settings(self) -> dict[str, Any]:
        """The learning and inference settings, as plain values (stored with the study)."""
        buffer = asdict(self.buffer)
        buffer["base_priority"] = {str(k): v for k, v in self.buffer.base_priority.items()}
        layout = load_layout(self.layout)
        return {
            "layout_sha256": hashlib.sha256(repr(layout).encode()).hexdigest(),
            "lhft": self.lhft,
            "robot": self.robot,
            "sppo": asdict(self.sppo),
            "buffer": buffer,
            "inference": asdict(self.inference),
            "population": self.population.settings(),
            **({"arbitration": {k: dict(v) for k, v in self.arbitration.items()}}
               if self.arbitration else {}),
            **({"order": self.procedure.order} if self.procedure.order != "fixed" else {}),
        }  # fmt: skip

    def with_absolute_files(self) -> StudyConfig:
        """A copy whose policy and layout, where they name files, are absolute paths: what a
        worker (a Ray task on another node, in another folder) is handed."""
        shipped = {"base", *available_layouts()}  # names, not files
        files = {
            name: str(Path(value).resolve())
            for name, value in (("policy", self.policy), ("layout", self.layout))
            if value not in shipped and Path(value).is_file()
        }
        return self.with_overrides(**files)

    def with_overrides(self, **values: Any) -> StudyConfig:
        """A copy with the given top-level fields replaced (``None`` values are ignored)."""
        return replace(self, **{k: v for k, v in values.items() if v is not None})


_SECTIONS: dict[str, type[Any]] = {
    "sppo": SPPOConfig,
    "buffer": BufferConfig,
    "inference": InferenceConfig,
    "population": PopulationConfig,
    "procedure": ProcedureConfig,
    "ros": RosConfig,
}


def _section(name: str, raw: Any, source: str) -> Any:
    cls = _SECTIONS[name]
    if not isinstance(raw, Mapping):
        raise ConfigError(f"study file {source}: '{name}' must be a table [{name}]")
    allowed = {f.name for f in fields(cls)} - ({"seed"} if name == "sppo" else set())
    for key in raw:
        if name == "sppo" and key == "seed":
            continue  # refused below, with why
        if key not in allowed:
            raise ConfigError(
                f"study file {source}: unknown field '{name}.{key}'; allowed: "
                + ", ".join(sorted(allowed))
            )
    if name == "sppo" and "seed" in raw:  # each run's is derived from the study's seed
        raise ConfigError(
            f"study file {source}: field 'sppo.seed' = {raw['seed']!r} is not a setting of a "
            "study: each run's shuffling seed is derived from [study] seed; set that instead"
        )
    values = {
        k: tuple(v) if isinstance(v, list) else (dict(v) if isinstance(v, Mapping) else v)
        for k, v in raw.items()
    }
    where = f"study file {source}:"
    try:
        built = cls(**values)
    except ConfigError as error:  # the class's own message names the field
        raise ConfigError(f"{where} in [{name}]: {error}") from None
    except (SharedAutonomyError, TypeError, ValueError) as error:
        check_types(cls, raw, where, prefix=f"{name}.")  # a wrong type, named
        raise ConfigError(f"{where} in [{name}]: {error}") from None
    check_types(cls, raw, where, prefix=f"{name}.")  # one the class let through (a bool)
    return built


def _arbitration_section(raw: Any, source: str) -> dict[str, dict[str, Any]]:
    """``[arbitration.<name>]`` tables: each checked against that arbitration's settings."""
    if not isinstance(raw, Mapping) or not all(isinstance(v, Mapping) for v in raw.values()):
        raise ConfigError(
            f"study file {source}: 'arbitration' must hold tables [arbitration.<name>], e.g. "
            "[arbitration.blend]"
        )
    try:
        for method, values in raw.items():
            settings_of(method, values)
    except ConfigError as error:
        raise ConfigError(f"study file {source}: in [arbitration]: {error}") from None
    return {str(k): dict(v) for k, v in raw.items()}


def load_study_config(path: str | Path) -> StudyConfig:
    """Read a study TOML file; a bad file raises :class:`ConfigError` naming the field."""
    source = str(path)
    try:
        data = tomllib.loads(read_text(Path(path), "study file"))
    except FileNotFoundError:
        raise ConfigError(f"--study {source!r}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"--study {source!r} is a folder: give the study's .toml file") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"study file {source} is not valid TOML: {error}") from None
    unknown = sorted(set(data) - {"study", "arbitration", *_SECTIONS})
    if unknown:
        raise ConfigError(
            f"study file {source}: unknown section [{unknown[0]}]; allowed: "
            + ", ".join(["study", *_SECTIONS, "arbitration"])
        )
    top = data.get("study", {})
    if not isinstance(top, Mapping):
        raise ConfigError(f"study file {source}: 'study' must be a table [study]")
    allowed = {f.name for f in fields(StudyConfig)} - set(_SECTIONS) - {"arbitration"}
    for key in top:
        if key not in allowed:
            raise ConfigError(
                f"study file {source}: unknown field 'study.{key}'; allowed: "
                + ", ".join(sorted(allowed))
            )
    values: dict[str, Any] = {}
    for key, value in top.items():
        expected = {f.name: f.type for f in fields(StudyConfig)}[key]
        if key == "experiments":
            if not isinstance(value, list):
                raise ConfigError(
                    f"study file {source}: field 'study.experiments' = {value!r} must be a list"
                )
            value = tuple(str(v) for v in value)
        elif expected in ("int", "bool", "str"):
            kind = {"int": int, "bool": bool, "str": str}[expected]
            if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
                raise ConfigError(
                    f"study file {source}: field 'study.{key}' = {value!r} must be {expected}"
                )
        values[key] = value
    for name in _SECTIONS:
        if name in data:
            values[name] = _section(name, data[name], source)
    if "arbitration" in data:
        values["arbitration"] = _arbitration_section(data["arbitration"], source)
    try:
        return StudyConfig(**values)
    except ConfigError as error:
        raise ConfigError(f"study file {source}: {error}") from None
