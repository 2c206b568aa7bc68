"""The dataset row: its columns (name, Arrow type, meaning), building one row from a command in
a placed scene, writing rows as Parquet, and reading a Parquet file of rows back validated.

Every source of rows (``mmintent.data.sources``), the tests, training and evaluation use this
one definition; ``docs/dataset.md`` describes the same columns for a reader. The column types
are fixed so that the same rows always give the same bytes.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from mmintent.core import geometry
from mmintent.core.errors import DataError
from mmintent.core.inputs import command_problem
from mmintent.core.intents import INTENTS, intent_name
from mmintent.core.scene_features import SCENE_DIM, check_feature_matrix, features_text
from mmintent.data.conditions import Placement


@dataclass(frozen=True)
class Column:
    """One column of a dataset file."""

    name: str
    type: pa.DataType
    meaning: str


COLUMNS: tuple[Column, ...] = (
    Column("id", pa.string(), "unique row id: trial:annotation:command:k"),
    Column("split", pa.string(), "train, valid, test, or the name of a single split"),
    Column("scene", pa.string(), "the environment (ALFRED floor plan); never in two splits"),
    Column("trial_id", pa.string(), "the trajectory the annotation belongs to"),
    Column("ann_idx", pa.int64(), "the annotation's index within its trajectory"),
    Column("command", pa.string(), "H or a run of the segments G1, P, G2, U (e.g. G1PG2)"),
    Column("multi_intent", pa.bool_(), "whether the command is a run of two or more segments"),
    Column("text", pa.string(), "the command's words"),
    Column("condition", pa.string(), "the placement condition of the instance"),
    Column("holding", pa.bool_(), "whether the agent holds the target"),
    Column("agent_x", pa.float64(), "the agent's x, metres"),
    Column("agent_z", pa.float64(), "the agent's z, metres"),
    Column("agent_heading", pa.float64(), "the agent's heading, degrees (0 faces +z)"),
    Column("target_type", pa.string(), "the target's object type, e.g. Book"),
    Column("target_x", pa.float64(), "the target's x, metres (the agent's when held)"),
    Column("target_z", pa.float64(), "the target's z, metres (the agent's when held)"),
    Column("receptacle_type", pa.string(), "the receptacle's object type, e.g. Shelf"),
    Column("receptacle_x", pa.float64(), "the receptacle's x, metres"),
    Column("receptacle_z", pa.float64(), "the receptacle's z, metres"),
    Column("features", pa.list_(pa.float64()),
           f"the scene features {features_text()} (mmintent.core.scene_features)"),
    Column("intent", pa.string(), "the label: the actions joined by '+'"),
    Column("actions", pa.list_(pa.string()), "the label as a list of actions"),
    Column("augmented", pa.bool_(), "whether the row is a multi-intent (augmented) command"),
    # Added after the paper's columns, which stay as they were.
    Column("origin_type", pa.string(),
           "the type of the receptacle the target lies on at the start (null if unknown)"),
    Column("entities", pa.list_(pa.struct([
        ("entity", pa.string()), ("start", pa.int64()), ("end", pa.int64()),
        ("value", pa.string()), ("object_type", pa.string())])),
           "the words naming the target, receptacle and origin: character spans into text "
           "(mmintent.data.mentions)"),
    Column("target_id", pa.string(), "the target's id in the trajectory's real room "
                                     "(rooms.parquet, mmintent.data.rooms); null if unknown"),
    Column("receptacle_id", pa.string(), "the receptacle's id in the real room"),
    Column("origin_id", pa.string(), "the origin's id in the real room (null if unknown)"),
)
SCHEMA = pa.schema([(column.name, column.type) for column in COLUMNS])
COLUMN_NAMES: tuple[str, ...] = tuple(SCHEMA.names)
REQUIRED_FOR_LABELS = ("text", "features", "intent")  # what training and evaluation read
OPTIONAL_CONTEXT = ("id", "command", "condition")  # carried along for error reports


@dataclass(slots=True)
class Row:
    """One dataset row: the columns of ``COLUMNS`` in order, then ``start_pose`` (whether the
    agent stands at its real start pose; counted in the data card, not written)."""

    id: str
    split: str
    scene: str
    trial_id: str
    ann_idx: int
    command: str
    multi_intent: bool
    text: str
    condition: str
    holding: bool
    agent_x: float
    agent_z: float
    agent_heading: float
    target_type: str
    target_x: float
    target_z: float
    receptacle_type: str
    receptacle_x: float
    receptacle_z: float
    features: list[float]
    intent: str
    actions: list[str]
    augmented: bool
    origin_type: str | None = None
    entities: list[dict] = field(default_factory=list)
    target_id: str | None = None
    receptacle_id: str | None = None
    origin_id: str | None = None
    start_pose: bool = False


assert tuple(f.name for f in fields(Row))[:len(COLUMN_NAMES)] == COLUMN_NAMES


def build_row(row_id: str, scene: str, trial_id: str, ann_idx: int, command: str, text: str,
              placement: Placement, target_type: str, receptacle_type: str,
              split: str = "") -> Row:
    """The row of ``command`` said as ``text`` in the placed scene ``placement``: the scene
    features by ``geometry.scene_features`` of the stored positions, the label by
    ``geometry.command_actions`` of those features."""
    features = geometry.scene_features(placement.agent, placement.heading_deg, placement.target,
                                       placement.receptacle, placement.holding)
    actions = geometry.command_actions(command, features)
    multi = len(geometry.command_segments(command)) > 1
    return Row(
        id=row_id, split=split, scene=scene, trial_id=trial_id, ann_idx=ann_idx,
        command=command, multi_intent=multi, text=text, condition=placement.condition,
        holding=placement.holding, agent_x=placement.agent[0], agent_z=placement.agent[1],
        agent_heading=placement.heading_deg, target_type=target_type,
        target_x=placement.target[0], target_z=placement.target[1],
        receptacle_type=receptacle_type, receptacle_x=placement.receptacle[0],
        receptacle_z=placement.receptacle[1], features=list(features),
        intent=intent_name(actions), actions=list(actions), augmented=multi,
        start_pose=placement.start_pose)


def rows_table(rows: Sequence[Row]) -> pa.Table:
    """``rows`` as an Arrow table of ``SCHEMA``."""
    return pa.table([pa.array([getattr(row, column.name) for row in rows], type=column.type)
                     for column in COLUMNS], schema=SCHEMA)


def write_rows(rows: Sequence[Row], path: Path) -> str:
    """Write ``rows`` to the Parquet file ``path`` (zstd), through a temporary name and a
    rename so that a reader never sees half a file; returns the file's SHA-256."""
    path = Path(path)
    temporary = path.parent / f".{path.name}.tmp"
    try:
        pq.write_table(rows_table(rows), temporary, compression="zstd")
        os.replace(temporary, path)
    except OSError as error:
        raise DataError(f"cannot write {path}: {error}") from None
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass(frozen=True)
class LabelledRows:
    """The validated rows of one data file, as training and evaluation read them."""

    data_file: Path  # the Parquet file they came from
    texts: list[str]  # N commands
    features: np.ndarray  # (N, SCENE_DIM) float64 scene features
    intents: list[str]  # N true intent names
    multi_intent: np.ndarray | None  # (N,) bool, or None when the file has no such column
    context: pd.DataFrame  # N rows of the optional columns id / command / condition


def _row_name(frame: pd.DataFrame, position: int) -> str:
    """'row 12 (id abc)' for error messages."""
    if "id" in frame.columns:
        return f"row {position} (id {frame['id'].iloc[position]!r})"
    return f"row {position}"


def _features_matrix(frame: pd.DataFrame, data_file: Path) -> np.ndarray:
    """The ``features`` column as an (N, SCENE_DIM) float64 array, checked against the feature
    table; DataError naming the first bad row."""
    out = np.empty((len(frame), SCENE_DIM), dtype=np.float64)
    for position, value in enumerate(frame["features"].to_numpy()):
        try:
            vector = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            vector = None
        if vector is None or vector.shape != (SCENE_DIM,):
            raise DataError(
                f"{data_file}: column 'features', {_row_name(frame, position)}: expected a "
                f"list of {SCENE_DIM} numbers {features_text()}, got {value!r}")
        out[position] = vector
    return check_feature_matrix(out, f"{data_file}: column 'features'",
                                lambda position: _row_name(frame, position))


def read_labelled_rows(data_file: Path) -> LabelledRows:
    """Read and validate ``data_file``: at least the columns text, features and intent (and
    optionally multi_intent); any Parquet file with them works, not only those ``prepare``
    writes. Every problem is a DataError naming the file and the column (and row) at fault."""
    data_file = Path(data_file)
    if not data_file.is_file():
        raise DataError(f"{data_file}: no such file (expected a Parquet file of dataset rows)")
    try:
        frame = pd.read_parquet(data_file)
    except Exception as error:  # pyarrow raises several types for damaged files
        raise DataError(f"{data_file}: not a readable Parquet file ({error})") from None
    missing = [column for column in REQUIRED_FOR_LABELS if column not in frame.columns]
    if missing:
        raise DataError(
            f"{data_file}: missing column(s) {', '.join(missing)}; expected at least "
            f"{', '.join(REQUIRED_FOR_LABELS)} (and optionally multi_intent)")
    if len(frame) == 0:
        raise DataError(f"{data_file}: holds no rows")
    frame = frame.reset_index(drop=True)
    texts = frame["text"].to_numpy()
    for position, text in enumerate(texts):
        problem = command_problem(text)  # the service's rules (mmintent.core.inputs)
        if problem is not None:
            shown = repr(text) if len(repr(text)) <= 60 else repr(text)[:57] + "..."
            raise DataError(f"{data_file}: column 'text', {_row_name(frame, position)}: "
                            f"{problem}, got {shown}")
    known = set(INTENTS)
    intents = frame["intent"].to_numpy()
    for position, intent in enumerate(intents):
        if not isinstance(intent, str) or intent not in known:
            raise DataError(
                f"{data_file}: column 'intent', {_row_name(frame, position)}: {intent!r} is "
                f"not one of the 16 intents (e.g. {INTENTS[0]!r}, {INTENTS[3]!r})")
    multi = None
    if "multi_intent" in frame.columns:
        values = frame["multi_intent"].to_numpy()
        for position, value in enumerate(values):
            if not isinstance(value, bool | np.bool_):
                raise DataError(f"{data_file}: column 'multi_intent', "
                                f"{_row_name(frame, position)}: expected true or false, "
                                f"got {value!r}")
        multi = values.astype(bool)
    context = frame[[c for c in OPTIONAL_CONTEXT if c in frame.columns]].copy()
    return LabelledRows(data_file, list(texts), _features_matrix(frame, data_file),
                        list(intents), multi, context)
