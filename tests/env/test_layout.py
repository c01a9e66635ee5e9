"""Layouts: the shipped files, and every way a file can be wrong."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from shared_autonomy.env import (
    Layout,
    WorldTables,
    available_layouts,
    layout_from_dict,
    load_layout,
)
from shared_autonomy.env.actions import Action
from shared_autonomy.errors import LayoutError


def test_paper_layout_matches_the_worked_example() -> None:
    layout = load_layout("paper")
    assert layout.rings == 4 and layout.sectors == (-3, 6)
    assert layout.start == (0, 0) and layout.storage == (0, -2) and layout.capacity == 1
    assert layout.objects == ((1, 1), (1, 0), (1, 4))
    tables = WorldTables.of(layout)
    mask = tables.masks[layout.cell_index((0, 0))]
    # §7.1: B is impermissible at r = 0, R is permissible at θ = 0.
    assert not mask[Action.B] and mask[Action.R] and mask[Action.L] and mask[Action.F]


def test_at_least_three_layouts_ship_and_load() -> None:
    names = available_layouts()
    assert {"paper", "lab", "wide"} <= set(names)
    for name in names:
        assert load_layout(name).name == name


def test_cell_index_round_trip() -> None:
    layout = load_layout("wide")
    for index in range(layout.n_cells):
        assert layout.cell_index(layout.cell_at(index)) == index


def _paper_dict() -> dict[str, Any]:
    return {
        "name": "t",
        "grid": {"rings": 4, "sectors": [-3, 6]},
        "task": {"start": [0, 0], "objects": [[1, 1], [1, 0]], "storage": [0, -2]},
    }


def _with(path: str, value: Any) -> dict[str, Any]:
    data = _paper_dict()
    *parents, key = path.split(".")
    node = data
    for parent in parents:
        node = node.setdefault(parent, {})
    node[key] = value
    return data


BAD_CASES = [
    ("grid.rings", 0, r"'grid\.rings' = 0 must be in 1\.\.64"),
    ("grid.rings", 10**9, r"'grid\.rings' = 1000000000 must be in 1\.\.64"),
    ("grid.sectors", [-50, 50], r"'grid\.sectors' = \[-50, 50\] spans more than 72 sectors"),
    ("name", "x/../../../escaped", r"field 'name' = 'x/\.\./\.\./\.\./escaped' must be 1 to 64"),
    ("name", 5, r"field 'name' = 5 must be 1 to 64 letters"),
    ("grid.sectors", [4, 2], r"'grid\.sectors' = \[4, 2\] is an empty sector range"),
    ("grid.sectors", [1], r"'grid\.sectors' = \[1\] must be a cell"),
    ("task.storage", [0, 9], r"'task\.storage' = \[0, 9\] is outside the band \(r in 0\.\.3"),
    ("task.storage", [4, 0], r"'task\.storage' = \[4, 0\] is outside the band"),
    ("task.start", [-1, 0], r"'task\.start' = \[-1, 0\] is outside the band"),
    ("task.objects", [[1, 1], [1, 1]], r"'task\.objects\[1\]' = \[1, 1\] overlaps another object"),
    ("task.objects", [[0, -2]], r"'task\.objects\[0\]' = \[0, -2\] overlaps the storage cell"),
    ("task.objects", [[0, 0]], r"'task\.objects\[0\]' = \[0, 0\] overlaps the start cell"),
    ("task.objects", [[7, 1]], r"'task\.objects\[0\]' = \[7, 1\] is outside the band"),
    ("task.objects", [], r"'task\.objects' is empty"),
    ("task.objects", [[1.5, 2]], r"'task\.objects\[0\]' = \[1\.5, 2\] must be a cell"),
    ("task.capacity", 0, r"'task\.capacity' = 0 must be in 1\.\.12"),
    ("task.capacity", 10**9, r"'task\.capacity' = 1000000000 must be in 1\.\.12"),
    ("task.capacity", "two", r"'task\.capacity' = 'two' must be an integer"),
    ("task.max_steps", 0, r"'task\.max_steps' = 0 must be in 1\.\.10000"),
    ("task.colour", "red", r"unknown field 'task\.colour'"),
    ("geometry.speed", -1.0, r"'geometry\.speed' = -1\.0 must be a positive number"),
    ("geometry.sector_width_deg", 40.0, r"exceeds 360 degrees"),
    ("geometry.height", 1.0, r"unknown field 'geometry\.height'"),
    ("durations.grab", 0, r"'durations\.grab' = 0\.0 must be a positive number"),
    ("reward.time_cost", "x", r"'reward\.time_cost' = 'x' must be a number"),
    ("extra", 1, r"unknown field 'extra'"),
    ("grid", 3, r"'grid' must be a table \[grid\] \(rings, sectors\), got 3"),
    ("geometry.speed", 10**400, r"'geometry\.speed' = 1000.* is too large for a number"),
    ("geometry.speed", "2.0", r"'geometry\.speed' = '2\.0' must be a number \(a number, not t"),
]


@pytest.mark.parametrize(("path", "value", "message"), BAD_CASES)
def test_bad_layout_names_field_value_and_range(path: str, value: Any, message: str) -> None:
    with pytest.raises(LayoutError, match=message):
        layout_from_dict(_with(path, value), source="bad.toml")


def test_a_band_with_no_free_cell_to_start_from_is_refused() -> None:
    """Pre-training starts from random free cells; with none, `reset()` failed in numpy."""
    full = {
        "name": "t",
        "grid": {"rings": 1, "sectors": [0, 1]},
        "task": {"start": [0, 0], "objects": [[0, 1]], "storage": [0, 0]},
    }
    with pytest.raises(LayoutError, match=r"no cell is free to start from .* widen 'grid'"):
        layout_from_dict(full, source="bad.toml")
    full["grid"] = {"rings": 1, "sectors": [0, 2]}
    assert layout_from_dict(full, source="ok.toml").n_cells == 3


def test_too_many_objects_and_a_non_utf8_file_are_named(tmp_path: Path) -> None:
    many = [[3, t] for t in range(-3, 7)] + [[2, 5], [2, 6], [2, 4]]
    with pytest.raises(LayoutError, match=r"'task\.objects' has 13 cells; at most 12"):
        layout_from_dict(_with("task.objects", many), source="bad.toml")
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(LayoutError, match=r"latin\.toml' is not UTF-8 text \(byte 11\)"):
        load_layout(latin)


def test_missing_sections_and_fields() -> None:
    data = _paper_dict()
    del data["task"]
    with pytest.raises(LayoutError, match=r"section \[task\] is missing"):
        layout_from_dict(data)
    data = _paper_dict()
    del data["grid"]["rings"]
    with pytest.raises(LayoutError, match=r"'grid\.rings' is missing"):
        layout_from_dict(data)


def test_bad_file_and_unknown_name(tmp_path: Path) -> None:
    with pytest.raises(LayoutError, match="neither a shipped layout"):
        load_layout("no-such-layout")
    broken = tmp_path / "broken.toml"
    broken.write_text("[grid\nrings = 4")
    with pytest.raises(LayoutError, match="not valid TOML"):
        load_layout(broken)
    good = tmp_path / "mine.toml"
    good.write_text(
        "[grid]\nrings = 2\nsectors = [0, 3]\n"
        "[task]\nstart = [0, 0]\nobjects = [[1, 3]]\nstorage = [0, 1]\n"
    )
    layout = load_layout(good)
    assert layout.name == "mine" and layout.objects == ((1, 3),)


def test_layout_objects_validate_on_construction() -> None:
    with pytest.raises(LayoutError, match=re.escape("'task.storage' = [9, 9]")):
        Layout(name="x", rings=2, sectors=(0, 3), start=(0, 0), objects=((1, 1),), storage=(9, 9))


def test_a_yaml_layout_is_the_same_layout_as_its_toml(tmp_path: Path) -> None:
    """SPEC: layouts are data (TOML/YAML); only TOML loaded, a YAML file was "not valid TOML"."""
    yaml = pytest.importorskip("yaml")
    import tomllib

    from shared_autonomy.env.layout import _shipped

    data = tomllib.loads(_shipped()["paper"].read_text(encoding="utf-8"))
    path = tmp_path / "paper.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    assert load_layout(path) == load_layout("paper")
    path.write_text("grid: [1, 2\n", encoding="utf-8")
    with pytest.raises(LayoutError, match=r"paper\.yaml' is not valid YAML"):
        load_layout(path)
    path.write_text("- 1\n- 2\n", encoding="utf-8")
    with pytest.raises(LayoutError, match="holds list, not a mapping"):
        load_layout(path)
    bad = dict(data, task={**data["task"], "capacity": 0})
    path.write_text(yaml.safe_dump(bad), encoding="utf-8")
    with pytest.raises(LayoutError, match=r"'task\.capacity' = 0 must be in 1\.\.12"):
        load_layout(path)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("rings", 4.5, r"'grid\.rings' = 4\.5 must be an integer"),
        ("rings", "4", r"'grid\.rings' = '4' must be an integer"),
        ("max_steps", 2.5, r"'task\.max_steps' = 2\.5 must be an integer"),
        ("capacity", True, r"'task\.capacity' = True must be an integer"),
        ("start", (0,), r"'task\.start' = \(0,\) must be 2 integers"),
        ("objects", ((1, 1), (1, "a")), r"'task\.objects\[1\]' = \(1, 'a'\) must be a cell"),
        ("geometry", {"speed": 1.0}, r"'geometry' = \{'speed': 1\.0\} must be a Geometry"),
    ],
)
def test_a_layout_built_in_code_names_a_field_of_the_wrong_type(
    field: str, value: Any, message: str
) -> None:
    """Construction validates every field (the class says so): a wrong type was Python's
    own TypeError, or accepted (rings = 4.5, then a crash in the environment)."""
    fields = {"name": "x", "rings": 4, "sectors": (-3, 6), "start": (0, 0),
              "objects": ((1, 1),), "storage": (0, -2)}  # fmt: skip
    with pytest.raises(LayoutError, match=message):
        Layout(**{**fields, field: value})


def test_cells_given_as_lists_make_a_hashable_layout_equal_to_the_tuple_one() -> None:
    as_lists = Layout(
        name="x", rings=4, sectors=[-3, 6], start=[0, 0], objects=[[1, 1]], storage=[0, -2]
    )  # type: ignore[arg-type]
    as_tuples = Layout(
        name="x", rings=4, sectors=(-3, 6), start=(0, 0), objects=((1, 1),), storage=(0, -2)
    )
    assert as_lists == as_tuples and hash(as_lists) == hash(as_tuples)


def test_a_file_without_a_name_whose_file_name_is_not_one_says_so(tmp_path: Path) -> None:
    data = _paper_dict()
    del data["name"]
    with pytest.raises(LayoutError, match=r"has no field 'name', and the name taken from its "
                       r"file name, '_site', is not one .* add name = "):  # fmt: skip
        layout_from_dict(data, source=str(tmp_path / "_site.toml"))


def test_an_error_names_its_file_once() -> None:
    message = str(_error_of(_with("geometry.sped", 1.0)))
    assert message.count("bad.toml") == 1, message


def _error_of(data: dict[str, Any]) -> LayoutError:
    with pytest.raises(LayoutError) as info:
        layout_from_dict(data, source="bad.toml")
    return info.value


def test_yamls_exponent_without_a_dot_gets_its_own_hint() -> None:
    """PyYAML reads 1e0 as text; in a TOML file a quoted number is just quoted."""
    with pytest.raises(LayoutError, match=r"= '1e0' must be a number \(YAML reads 1e0 as text"):
        layout_from_dict(_with("geometry.speed", "1e0"), source="site.yaml")
    with pytest.raises(LayoutError, match=r"= '1e0' must be a number \(a number, not text"):
        layout_from_dict(_with("geometry.speed", "1e0"), source="site.toml")
