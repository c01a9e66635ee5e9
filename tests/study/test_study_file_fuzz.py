"""Property test of the study file's boundary: whatever a TOML file holds, loading it gives a
:class:`StudyConfig` or a :class:`ConfigError` naming the problem, never another exception, and
writes nothing (issue 15's fuzz target, bounded to a few seconds)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared_autonomy.errors import ConfigError
from shared_autonomy.study.config import StudyConfig, load_study_config

FIELDS = {
    "study": ["name", "seed", "layout", "policy", "experiments", "participants", "episodes",
              "lhft", "robot", "nonsense"],
    "sppo": ["learning_rate", "clip_range", "gamma", "minibatch_size", "epochs", "bogus"],
    "buffer": ["capacity", "ageing", "min_priority", "base_priority"],
    "inference": ["beta", "mode", "accumulate", "hazard"],
    "population": ["leniency", "override_propensity", "arc_first_share", "rationality"],
    "nonsense": ["x"],
}  # fmt: skip

scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["EXP-1", "EXP-5", "paper", "grid", "argmax", "base"]),
)
values = st.one_of(
    scalars,
    st.lists(scalars, max_size=3),
    st.dictionaries(st.sampled_from(["override", "positive_rating", "x"]), scalars, max_size=2),
)


@st.composite
def documents(draw: st.DrawFn) -> dict[str, dict[str, Any]]:
    sections = draw(st.lists(st.sampled_from(sorted(FIELDS)), unique=True, max_size=4))
    return {
        name: draw(st.dictionaries(st.sampled_from(FIELDS[name]), values, max_size=4))
        for name in sections
    }


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string takes JSON's escapes
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"


def _toml(document: dict[str, dict[str, Any]]) -> str:
    lines = []
    for section, table in document.items():
        lines.append(f"[{section}]")
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
    return "\n".join(lines) + "\n"


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(document=documents())
def test_any_study_file_loads_or_names_its_problem(
    document: dict[str, dict[str, Any]], tmp_path: Path
) -> None:
    path = tmp_path / "study.toml"
    path.write_text(_toml(document), encoding="utf-8")
    before = sorted(p.name for p in tmp_path.iterdir())
    try:
        config = load_study_config(path)
    except ConfigError as error:
        assert str(error)  # a message, naming the file or the field
        assert "Traceback" not in str(error)
    else:
        assert isinstance(config, StudyConfig)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_files_of_the_wrong_kind_say_what_they_are(tmp_path: Path) -> None:
    """A database or a checkpoint given as a study file read "not UTF-8 text: save it as
    UTF-8"; a file with a byte-order mark (as some editors save) was "not valid TOML"."""
    database = tmp_path / "study.sqlite"
    database.write_bytes(b"SQLite format 3\x00" + bytes(100))
    with pytest.raises(ConfigError, match=r"is a SQLite database \(a study database\?\), not a"):
        load_study_config(database)
    checkpoint = tmp_path / "pi0.toml"
    checkpoint.write_bytes(b"PK\x03\x04" + bytes(30))
    with pytest.raises(ConfigError, match=r"is a zip archive \(a policy checkpoint\?\)"):
        load_study_config(checkpoint)
    marked = tmp_path / "bom.toml"
    marked.write_bytes(b"\xef\xbb\xbf[study]\nepisodes = 3\n")
    assert load_study_config(marked).episodes == 3


def test_an_empty_name_and_the_sppo_seed(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('[study]\nname = ""\n')
    with pytest.raises(ConfigError, match="study field 'name' = '' must be a name"):
        load_study_config(path)
    path.write_text("[sppo]\nlearnig_rate = 1e-3\n")
    with pytest.raises(ConfigError, match=r"unknown field 'sppo\.learnig_rate'") as refused:
        load_study_config(path)
    assert "seed" not in str(refused.value).split("allowed:")[1]  # then refused as a setting
    path.write_text("[sppo]\nseed = 3\n")
    with pytest.raises(ConfigError, match=r"'sppo\.seed' = 3 is not a setting of a study"):
        load_study_config(path)
