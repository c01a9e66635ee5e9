"""Layouts of the polar cell world (Block II), as data.

A layout is a TOML file (shipped ones live in ``env/layouts/``) loaded into a frozen
:class:`Layout` and validated: a bad file raises :class:`~shared_autonomy.errors.LayoutError`
naming the field, the value and the allowed range.

>>> layout = load_layout("paper")
>>> layout.rings, layout.sectors, layout.start, layout.storage
(4, (-3, 6), (0, 0), (0, -2))
>>> layout.objects
((1, 1), (1, 0), (1, 4))
>>> sorted(available_layouts())[:2]
['lab', 'paper']

File format (every section but ``[grid]`` and ``[task]`` is optional)::

    name = "paper"
    description = "..."
    [grid]
    rings = 4                 # radial rings r = 0..rings-1
    sectors = [-3, 6]         # angular sectors θ = -3..6, inclusive
    [task]
    start = [0, 0]
    objects = [[1, 1], [1, 0], [1, 4]]
    storage = [0, -2]
    capacity = 1              # objects the end-effector carries at once
    max_steps = 100           # truncation limit of an episode
    [geometry]                # the band around the base, for durations and drawing
    inner_radius = 2.0        # m, the crane's minimum reach
    ring_width = 1.5          # m
    sector_width_deg = 18.0
    speed = 0.5               # m/s of the end-effector along the envelope (option O1)
    [durations]               # option O2, the operations inside a cell, in s
    grab = 8.0                # fell and grab
    unload = 5.0
    [reward]                  # the task reward R1
    time_cost = 0.01          # per second of option time
    grab_bonus = 0.5
    unload_bonus = 1.0        # per object unloaded
    success_bonus = 0.0
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from shared_autonomy.errors import DependencyNotInstalled, LayoutError
from shared_autonomy.files import read_text

Cell = tuple[int, int]


@dataclass(frozen=True)
class Geometry:
    """The physical band the cells tile: used for option durations and for drawing.

    Defaults describe a feller-buncher crane (reach 2 m to 8 m, a half-disc in front of the
    machine); the robot backend rescales them to its own reach.
    """

    inner_radius: float = 2.0
    """Minimum reach of the crane, m (inner edge of ring 0)."""
    ring_width: float = 1.5
    """Radial width of one ring, m."""
    sector_width_deg: float = 18.0
    """Angular width of one sector, degrees."""
    speed: float = 0.5
    """End-effector speed along the envelope of manipulation (option O1), m/s."""

    def ring_radius(self, r: int) -> float:
        """Radius of the centre line of ring ``r``, m."""
        return self.inner_radius + (r + 0.5) * self.ring_width

    def angular_move_time(self, r: int) -> float:
        """Duration of an L/R move on ring ``r``: the arc length at the ring's centre / speed."""
        return self.ring_radius(r) * math.radians(self.sector_width_deg) / self.speed

    def radial_move_time(self) -> float:
        """Duration of an F/B move between neighbouring rings."""
        return self.ring_width / self.speed


@dataclass(frozen=True)
class Durations:
    """Durations of option O2, the operations inside a cell, s."""

    grab: float = 8.0
    """Fell and grab one object on arrival at its cell."""
    unload: float = 5.0
    """Unload everything carried on arrival at storage."""


@dataclass(frozen=True)
class TaskReward:
    """The task reward R1 (paper Eq. 4): option time costs, grabbing and storing pay."""

    time_cost: float = 0.01
    """Cost per second of option time (O1 motion and O2 operations)."""
    grab_bonus: float = 0.5
    """Paid when an object is grabbed."""
    unload_bonus: float = 1.0
    """Paid per object unloaded at storage."""
    success_bonus: float = 0.0
    """Paid once, on the step that stores the last object."""


@dataclass(frozen=True)
class Layout:
    """One task world: the band of cells, the objects, the storage and the limits.

    Construction validates every field; use :func:`load_layout` to read a file.
    """

    name: str
    rings: int
    """Number of radial rings; ``r ∈ 0..rings-1``."""
    sectors: tuple[int, int]
    """Inclusive range of angular sectors ``(θ_min, θ_max)``; may include negative values."""
    start: Cell
    objects: tuple[Cell, ...]
    storage: Cell
    capacity: int = 1
    max_steps: int = 100
    geometry: Geometry = field(default_factory=Geometry)
    durations: Durations = field(default_factory=Durations)
    reward: TaskReward = field(default_factory=TaskReward)
    description: str = ""

    def __post_init__(self) -> None:
        _check_types(self)
        # Cells as tuples of ints, whatever sequence they came as: a layout is hashable (the
        # planner and the world tables cache on it) and compares by value.
        for name in ("sectors", "start", "storage"):
            object.__setattr__(self, name, tuple(int(v) for v in getattr(self, name)))
        object.__setattr__(self, "objects", tuple(tuple(int(v) for v in c) for c in self.objects))
        _validate(self)

    @property
    def n_sectors(self) -> int:
        return self.sectors[1] - self.sectors[0] + 1

    @property
    def n_cells(self) -> int:
        return self.rings * self.n_sectors

    def contains(self, cell: Cell) -> bool:
        """True when ``cell`` lies inside the band."""
        r, theta = cell
        return 0 <= r < self.rings and self.sectors[0] <= theta <= self.sectors[1]

    def cell_index(self, cell: Cell) -> int:
        """Row-major index of ``cell``: ``r * n_sectors + (θ − θ_min)``."""
        if not self.contains(cell):
            raise LayoutError(
                f"cell {list(cell)} is outside layout {self.name!r}: "
                f"r must be in 0..{self.rings - 1} and θ in {self.sectors[0]}..{self.sectors[1]}"
            )
        return cell[0] * self.n_sectors + (cell[1] - self.sectors[0])

    def cell_at(self, index: int) -> Cell:
        """Inverse of :meth:`cell_index`."""
        r, offset = divmod(int(index), self.n_sectors)
        return (r, offset + self.sectors[0])


MAX_RINGS = 64
"""Largest ``grid.rings``. The environment plays any valid layout; the exact planner (cells ×
(capacity + 1) × 2^objects states over ``max_steps + 1`` stages), which pre-training, the
simulated operators and the arbitration baselines need, refuses a layout beyond its memory
budget (:data:`shared_autonomy.planner.PLANNER_BUDGET_BYTES`)."""
MAX_SECTORS = 72
"""Largest number of sectors ``θ_max − θ_min + 1``."""
MAX_OBJECTS = 12
"""Most objects in ``task.objects`` (the planner and pre-training enumerate 2^objects)."""
MAX_STEPS = 10_000
"""Largest ``task.max_steps``."""
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
"""A layout name: it becomes part of file names (cached base policies), so no path parts."""


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def _is_cell(value: Any) -> bool:
    return (
        isinstance(value, tuple | list | np.ndarray)
        and len(value) == 2
        and all(_is_int(v) for v in value)
    )


def _check_types(layout: Layout) -> None:
    """Every field of a layout built in code is of its type (a file's fields are checked as
    they are read): otherwise the checks below fail with Python's own ``TypeError``."""
    where = f"layout {layout.name!r}"  # the name is _validate's to check
    numbers: tuple[tuple[str, Any], ...] = (
        ("grid.rings", layout.rings),
        ("task.capacity", layout.capacity),
        ("task.max_steps", layout.max_steps),
    )
    for name, value in numbers:
        if not _is_int(value):
            raise LayoutError(f"{where}: field '{name}' = {value!r} must be an integer")
    cells: tuple[tuple[str, Any], ...] = (
        ("grid.sectors", layout.sectors),
        ("task.start", layout.start),
        ("task.storage", layout.storage),
    )
    for name, value in cells:
        if not _is_cell(value):
            raise LayoutError(f"{where}: field '{name}' = {value!r} must be 2 integers")
    if not isinstance(layout.objects, tuple | list):
        raise LayoutError(
            f"{where}: field 'task.objects' = {layout.objects!r} must be a sequence of cells"
        )
    for k, cell in enumerate(layout.objects):
        if not _is_cell(cell):
            raise LayoutError(
                f"{where}: field 'task.objects[{k}]' = {cell!r} must be a cell [r, θ] of 2 integers"
            )
    sections: tuple[tuple[str, Any, type], ...] = (
        ("geometry", layout.geometry, Geometry),
        ("durations", layout.durations, Durations),
        ("reward", layout.reward, TaskReward),
    )
    for name, value, cls in sections:
        if not isinstance(value, cls):
            raise LayoutError(f"{where}: field '{name}' = {value!r} must be a {cls.__name__}")
    if not isinstance(layout.description, str):
        raise LayoutError(f"{where}: field 'description' = {layout.description!r} must be a string")


def _validate(layout: Layout) -> None:
    where = f"layout {layout.name!r}"
    if not isinstance(layout.name, str) or not NAME_PATTERN.fullmatch(layout.name):
        raise LayoutError(
            f"{where}: field 'name' = {layout.name!r} must be 1 to 64 letters, digits, '_', '.' "
            "or '-', starting with a letter or digit (it names files)"
        )
    if layout.rings < 1 or layout.rings > MAX_RINGS:
        raise LayoutError(f"{where}: field 'grid.rings' = {layout.rings} must be in 1..{MAX_RINGS}")
    if layout.sectors[1] - layout.sectors[0] + 1 > MAX_SECTORS:
        raise LayoutError(
            f"{where}: field 'grid.sectors' = {list(layout.sectors)} spans more than "
            f"{MAX_SECTORS} sectors"
        )
    if len(layout.objects) > MAX_OBJECTS:
        raise LayoutError(
            f"{where}: field 'task.objects' has {len(layout.objects)} cells; at most {MAX_OBJECTS}"
        )
    lo, hi = layout.sectors
    if lo > hi:
        raise LayoutError(
            f"{where}: field 'grid.sectors' = [{lo}, {hi}] is an empty sector range: "
            "give [θ_min, θ_max] with θ_min <= θ_max"
        )
    band = f"r in 0..{layout.rings - 1} and θ in {lo}..{hi}"
    for name, cell in (("task.start", layout.start), ("task.storage", layout.storage)):
        if not layout.contains(cell):
            raise LayoutError(
                f"{where}: field '{name}' = {list(cell)} is outside the band ({band})"
            )
    if not layout.objects:
        raise LayoutError(f"{where}: field 'task.objects' is empty: give at least one object cell")
    _validate_objects(layout, where, band)
    if not 1 <= layout.capacity <= MAX_OBJECTS:  # the planner's states grow with it
        raise LayoutError(
            f"{where}: field 'task.capacity' = {layout.capacity} must be in 1..{MAX_OBJECTS} "
            "(more than the objects is never carried)"
        )
    if layout.n_cells <= len(set(layout.objects) | {layout.storage}):
        raise LayoutError(
            f"{where}: every cell of the band holds an object or storage, so no cell is free "
            "to start from (pre-training starts from random free cells): widen 'grid'"
        )
    if layout.max_steps < 1 or layout.max_steps > MAX_STEPS:
        raise LayoutError(
            f"{where}: field 'task.max_steps' = {layout.max_steps} must be in 1..{MAX_STEPS}"
        )
    _validate_numbers(layout, where)


def _validate_objects(layout: Layout, where: str, band: str) -> None:
    seen: set[Cell] = set()
    for k, cell in enumerate(layout.objects):
        field_name = f"task.objects[{k}]"
        if not layout.contains(cell):
            raise LayoutError(
                f"{where}: field '{field_name}' = {list(cell)} is outside the band ({band})"
            )
        if cell in seen:
            raise LayoutError(
                f"{where}: field '{field_name}' = {list(cell)} overlaps another object: "
                "each cell holds at most one object"
            )
        if cell == layout.storage:
            raise LayoutError(
                f"{where}: field '{field_name}' = {list(cell)} overlaps the storage cell"
            )
        if cell == layout.start:
            raise LayoutError(
                f"{where}: field '{field_name}' = {list(cell)} overlaps the start cell: "
                "objects are grabbed on arrival, so none may sit where the episode starts"
            )
        seen.add(cell)


def _validate_numbers(layout: Layout, where: str) -> None:
    for section, values in (("geometry", layout.geometry), ("durations", layout.durations)):
        for f in fields(values):
            value = getattr(values, f.name)
            if not (math.isfinite(value) and value > 0):
                raise LayoutError(
                    f"{where}: field '{section}.{f.name}' = {value} must be a positive number"
                )
    if layout.geometry.sector_width_deg * layout.n_sectors > 360.0:
        raise LayoutError(
            f"{where}: field 'geometry.sector_width_deg' = {layout.geometry.sector_width_deg} "
            f"times {layout.n_sectors} sectors exceeds 360 degrees"
        )
    for f in fields(layout.reward):
        value = getattr(layout.reward, f.name)
        if not math.isfinite(value):
            raise LayoutError(f"{where}: field 'reward.{f.name}' = {value} must be finite")


# --------------------------------------------------------------------------- loading


def _cell(value: Any, name: str, where: str) -> Cell:
    if not _is_cell(value):
        raise LayoutError(
            f"{where}: field '{name}' = {value!r} must be a cell [r, θ] of 2 integers"
        )
    return (int(value[0]), int(value[1]))


def _section(
    data: Mapping[str, Any],
    key: str,
    cls: type[Any],
    where: str,
    required: bool = False,
    yaml: bool = False,
) -> Any:
    raw = data.get(key)
    if raw is None:
        if required:
            raise LayoutError(f"{where}: section [{key}] is missing")
        return cls()
    if not isinstance(raw, Mapping):
        raise LayoutError(f"{where}: '{key}' must be a table [{key}], got {raw!r}")
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise LayoutError(
            f"{where}: unknown field '{key}.{unknown[0]}'; allowed in [{key}]: "
            + ", ".join(sorted(allowed))
        )
    values = {}
    for name, value in raw.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            hint = ""
            if isinstance(value, str) and _reads_as_number(value):
                # YAML 1.1 reads an exponent without a dot (1e0) as text; elsewhere it is quoted
                hint = (
                    " (YAML reads 1e0 as text: write 1.0e+0, or 1.0)"
                    if yaml and not re.fullmatch(r"[-+]?\d+(\.\d*)?", value.strip())
                    else " (a number, not text: write it without quotes)"
                )
            raise LayoutError(f"{where}: field '{key}.{name}' = {value!r} must be a number{hint}")
        try:
            values[name] = float(value)
        except OverflowError:
            raise LayoutError(
                f"{where}: field '{key}.{name}' = {value} is too large for a number"
            ) from None
    return cls(**values)


def _reads_as_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _grid_and_task(
    data: Mapping[str, Any], where: str
) -> tuple[Mapping[str, Any], Mapping[str, Any]]:
    """The [grid] and [task] tables, after checking the file's fields are known and complete."""
    allowed_top = {"name", "description", "grid", "task", "geometry", "durations", "reward"}
    unknown = sorted(set(data) - allowed_top)
    if unknown:
        raise LayoutError(
            f"{where}: unknown field '{unknown[0]}'; allowed: " + ", ".join(sorted(allowed_top))
        )
    grid = data.get("grid")
    task = data.get("task")
    for key, table, holds in (
        ("grid", grid, "rings, sectors"),
        ("task", task, "start, objects, storage"),
    ):
        if table is None:
            raise LayoutError(f"{where}: section [{key}] is missing ({holds})")
        if not isinstance(table, Mapping):
            raise LayoutError(f"{where}: '{key}' must be a table [{key}] ({holds}), got {table!r}")
    assert isinstance(grid, Mapping) and isinstance(task, Mapping)
    for key, table, allowed in (
        ("grid", grid, {"rings", "sectors"}),
        ("task", task, {"start", "objects", "storage", "capacity", "max_steps"}),
    ):
        extra = sorted(set(table) - allowed)
        if extra:
            raise LayoutError(
                f"{where}: unknown field '{key}.{extra[0]}'; allowed in [{key}]: "
                + ", ".join(sorted(allowed))
            )
    for key, table, required in (
        ("grid", grid, ("rings", "sectors")),
        ("task", task, ("start", "objects", "storage")),
    ):
        for item in required:
            if item not in table:
                raise LayoutError(f"{where}: field '{key}.{item}' is missing")
    return grid, task


def layout_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Layout:
    """Build a :class:`Layout` from the parsed contents of a layout file."""
    name = data.get("name", re.sub(r"[^A-Za-z0-9_.-]", "_", Path(source).stem) or "layout")
    where = f"layout {name!r} ({source})"
    if "name" not in data and not NAME_PATTERN.fullmatch(name):
        raise LayoutError(
            f"{where}: the layout has no field 'name', and the name taken from its file name, "
            f"{name!r}, is not one (1 to 64 letters, digits, '_', '.' or '-', starting with a "
            'letter or digit): add name = "..." to the file, or rename the file'
        )
    grid, task = _grid_and_task(data, where)
    rings = grid["rings"]
    if not _is_int(rings):
        raise LayoutError(f"{where}: field 'grid.rings' = {rings!r} must be an integer")
    sectors = _cell(grid["sectors"], "grid.sectors", where)
    objects_raw = task["objects"]
    if not isinstance(objects_raw, list):
        raise LayoutError(
            f"{where}: field 'task.objects' = {objects_raw!r} must be a list of cells [r, θ]"
        )
    objects = tuple(_cell(c, f"task.objects[{k}]", where) for k, c in enumerate(objects_raw))
    ints = {}
    for item, default in (("capacity", 1), ("max_steps", 100)):
        value = task.get(item, default)
        if not _is_int(value):
            raise LayoutError(f"{where}: field 'task.{item}' = {value!r} must be an integer")
        ints[item] = value
    description = data.get("description", "")
    if not isinstance(description, str):
        raise LayoutError(f"{where}: field 'description' = {description!r} must be a string")
    # Everything read before the layout is built: the errors of reading name the source in
    # ``where`` already; only the layout's own checks need it added.
    start = _cell(task["start"], "task.start", where)
    storage = _cell(task["storage"], "task.storage", where)
    yaml = Path(source).suffix.lower() in (".yaml", ".yml")
    geometry = _section(data, "geometry", Geometry, where, yaml=yaml)
    durations = _section(data, "durations", Durations, where, yaml=yaml)
    reward = _section(data, "reward", TaskReward, where, yaml=yaml)
    try:
        return Layout(
            name=name,
            rings=rings,
            sectors=sectors,
            start=start,
            objects=objects,
            storage=storage,
            capacity=ints["capacity"],
            max_steps=ints["max_steps"],
            geometry=geometry,
            durations=durations,
            reward=reward,
            description=description,
        )
    except LayoutError as error:
        raise LayoutError(f"{error} (in {source})") from None


def _shipped() -> dict[str, Path]:
    folder = resources.files("shared_autonomy.env") / "layouts"
    return {
        Path(entry.name).stem: Path(str(entry))
        for entry in folder.iterdir()
        if entry.name.endswith(".toml")
    }


def available_layouts() -> list[str]:
    """Names of the layouts shipped with the package."""
    return sorted(_shipped())


def load_layout(name_or_path: str | Path | Layout) -> Layout:
    """Load a shipped layout by name, or a layout file by path.

    Raises:
        LayoutError: unknown name, unreadable file, or invalid contents.
    """
    if isinstance(name_or_path, Layout):
        return name_or_path
    shipped = _shipped()
    text = str(name_or_path)
    if text in shipped:
        path = shipped[text]
    else:
        path = Path(text)
        if not path.is_file():
            raise LayoutError(
                f"layout {text!r} is neither a shipped layout ({', '.join(sorted(shipped))}) "
                "nor an existing .toml (or .yaml) file"
            )
    source = read_text(path, "layout file", LayoutError)
    if path.suffix.lower() in YAML_SUFFIXES:
        return layout_from_dict(_yaml(source, path), source=str(path))
    try:
        data = tomllib.loads(source)
    except tomllib.TOMLDecodeError as error:
        raise LayoutError(f"layout file {str(path)!r} is not valid TOML: {error}") from None
    return layout_from_dict(data, source=str(path))


YAML_SUFFIXES = (".yaml", ".yml")
"""A layout file with one of these suffixes is read as YAML (the same fields as the TOML)."""


def _yaml(source: str, path: Path) -> Mapping[str, Any]:
    """A YAML layout's contents (PyYAML's safe loader: plain data only)."""
    try:
        import yaml  # type: ignore[import-untyped]
    except ModuleNotFoundError:
        raise DependencyNotInstalled(
            "PyYAML", "yaml", f"needed to read the YAML layout {str(path)!r}"
        ) from None
    try:
        data = yaml.safe_load(source)
    except yaml.YAMLError as error:
        raise LayoutError(f"layout file {str(path)!r} is not valid YAML: {error}") from None
    if not isinstance(data, Mapping):
        raise LayoutError(
            f"layout file {str(path)!r} holds {type(data).__name__}, not a mapping of the "
            "layout's fields (name, grid, task, ...)"
        )
    return data
