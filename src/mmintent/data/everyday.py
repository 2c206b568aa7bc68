"""The everyday-phrasing set: commands as people say them to a robot at home ("grab the mug",
"toss it in the bin", "bring me the remote"), unlike ALFRED's long typed instructions, each
placed in scenes under every condition by the dataset's own rules (``conditions.place``,
``geometry.scene_features``, ``geometry.command_actions``), so every row's intent is exact.

Two sets of commands (command type, target and receptacle object types, text) were written
for this project, independently, with different objects and phrasings: the test set
``data/resources/everyday_commands.tsv`` (the figure reported) and the development set
``data/resources/everyday_dev.tsv`` (what the training-time augmentation is tuned against,
so that the test set stays a held-out measurement). ``everyday_frame`` gives the rows in the
dataset's row schema, ``write_everyday`` the Parquet file that ``mmintent evaluate`` and
``mmintent robustness`` read like the test split.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq

from mmintent.core import geometry
from mmintent.core.errors import DataError
from mmintent.data.conditions import (
    FAR, NEAR_ANGLED, NEAR_FACING, RECEP_FAR, RECEP_NEAR, REAL, place,
)
from mmintent.data.perturbations import content_rng
from mmintent.data.rows import COLUMN_NAMES, build_row, rows_table
from mmintent.data.sources.synthetic import random_real_scene

COMMANDS_FILE = "everyday_commands.tsv"
# The packaged sets by name: "test" is the one reported, "dev" the one tuned against.
EVERYDAY_SETS = {"test": COMMANDS_FILE, "dev": "everyday_dev.tsv"}
SPLIT = "everyday"
_HEADER = ("command", "target_type", "receptacle_type", "text")
# Every condition of the next object, and for a target not yet held, of the target against
# its receptacle (with the target in the hands, its place does not matter).
NOT_HOLDING_CONDITIONS = tuple((pre, carry) for pre in (NEAR_FACING, NEAR_ANGLED, FAR)
                               for carry in (RECEP_NEAR, RECEP_FAR))
HOLDING_CONDITIONS = tuple((pre, REAL) for pre in (NEAR_FACING, NEAR_ANGLED, FAR))


@dataclass(frozen=True)
class EverydayCommand:
    """One written command."""

    command: str  # command type: G1, P, G2, U, G1P, PG2, G2U, G1PG2, PG2U, G1PG2U or H
    target_type: str  # the object acted on, e.g. Mug
    receptacle_type: str  # where it goes, e.g. Sink ("Person": into the speaker's hands)
    text: str  # what is said


def read_tsv(path: Path | None, packaged: str, header: tuple[str, ...]
             ) -> tuple[str, list[tuple[int, list[str]]]]:
    """The rows of a tab-separated file: ``path``, or the packaged ``resources/packaged``;
    its name for messages and (line number, stripped fields) of each row after the header,
    comments and blank lines skipped. DataError naming the file and the line: unreadable, no
    ``header`` first, a row without one non-empty field a column."""
    if path is None:
        source = resources.files("mmintent.data") / "resources" / packaged
        name, content = f"mmintent/data/resources/{packaged}", source.read_text("utf-8")
    else:
        name = str(path)
        try:
            content = Path(path).read_text("utf-8")
        except OSError as error:
            raise DataError(f"{path}: cannot read the commands ({error})") from None
    rows, header_seen = [], False
    for number, line in enumerate(content.splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        fields = line.split("\t")
        if not header_seen:
            if tuple(f.strip() for f in fields) != header:
                raise DataError(f"{name}: line {number}: expected the header "
                                f"{' / '.join(header)} (tab-separated)")
            header_seen = True
            continue
        if len(fields) != len(header) or not all(f.strip() for f in fields):
            raise DataError(f"{name}: line {number}: expected {len(header)} non-empty "
                            f"tab-separated fields ({', '.join(header)}), got {line!r}")
        rows.append((number, [f.strip() for f in fields]))
    return name, rows


def read_commands(path: Path | None = None, set_name: str = "test") -> list[EverydayCommand]:
    """The commands of ``path`` (default: the packaged set ``set_name`` of ``EVERYDAY_SETS``);
    DataError naming the line at fault for a malformed file."""
    if path is None and set_name not in EVERYDAY_SETS:
        raise DataError(f"unknown everyday set {set_name!r}: expected one of "
                        f"{', '.join(EVERYDAY_SETS)} or a commands file (.tsv)")
    name, rows = read_tsv(path, EVERYDAY_SETS.get(set_name, COMMANDS_FILE), _HEADER)
    commands, seen = [], set()
    for number, fields in rows:
        command = EverydayCommand(*fields)
        if command.command not in geometry.COMMANDS:
            raise DataError(f"{name}: line {number}: command type {command.command!r} is not "
                            f"one of {', '.join(geometry.COMMANDS)}")
        if (command.command, command.text) in seen:
            raise DataError(f"{name}: line {number}: {command.text!r} is already a "
                            f"{command.command} command")
        seen.add((command.command, command.text))
        commands.append(command)
    if not commands:
        raise DataError(f"{name}: no commands")
    return commands


def resolve_set(spec: str) -> tuple[list[EverydayCommand], str]:
    """The commands named by ``spec`` (a packaged set's name, "test" or "dev", or the path of
    a commands file of the same format) and the name their scores go by: "everyday" for the
    test set, "everyday dev" for the development set, "everyday FILE" for a file."""
    if spec in EVERYDAY_SETS:
        return read_commands(set_name=spec), "everyday" if spec == "test" else f"everyday {spec}"
    if not spec.endswith(".tsv"):
        raise DataError(f"everyday set {spec!r}: expected one of {', '.join(EVERYDAY_SETS)} "
                        "or a commands file ending in .tsv")
    return read_commands(Path(spec)), f"everyday {Path(spec).name}"


def conditions_of(command: str) -> tuple[tuple[str, str], ...]:
    """The (next object, target vs receptacle) conditions a command is placed in."""
    return HOLDING_CONDITIONS if geometry.command_holding(command) else NOT_HOLDING_CONDITIONS


def everyday_rows(commands: list[EverydayCommand] | None = None, seed: int = 0) -> list:
    """One row (``mmintent.data.rows.Row``) per command and condition. Each command gets its
    own made-up room, seeded by its content and ``seed``."""
    commands = read_commands() if commands is None else commands
    rows = []
    for number, item in enumerate(commands):
        rng = content_rng("everyday", seed, item.command, item.target_type,
                          item.receptacle_type, item.text)
        real = random_real_scene(rng)
        holding = geometry.command_holding(item.command)
        for k, (pre, carry) in enumerate(conditions_of(item.command)):
            placement = place(rng, real, holding, pre, carry)
            row = build_row(f"everyday:{number}:{item.command}:{k}", f"Everyday{number}",
                            f"everyday_{number}", 0, item.command, item.text, placement,
                            item.target_type, item.receptacle_type, split=SPLIT)
            next_distance = row.features[1] if holding else row.features[0]
            if geometry.reach_condition(next_distance, row.features[3]) != pre:  # a bug
                raise RuntimeError(f"placement for {pre} has features {row.features}")
            rows.append(row)
    return rows


def everyday_frame(commands: list[EverydayCommand] | None = None, seed: int = 0) -> pd.DataFrame:
    """The rows of ``everyday_rows`` as a data frame of the dataset's columns."""
    return rows_table(everyday_rows(commands, seed)).to_pandas()[list(COLUMN_NAMES)]


def write_everyday(out_file: Path, seed: int = 0, commands_file: Path | None = None,
                   set_name: str = "test") -> Path:
    """Write the everyday set (``commands_file``, else the packaged set ``set_name``) as one
    Parquet file (the test split's schema); refuses to overwrite a file that is not a Parquet
    file."""
    out_file = Path(out_file)
    if out_file.suffix != ".parquet":
        raise DataError(f"{out_file}: expected a file name ending in .parquet")
    table = rows_table(everyday_rows(read_commands(commands_file, set_name), seed))
    try:
        out_file.parent.mkdir(parents=True, exist_ok=True)
        temporary = out_file.with_name(f".{out_file.name}.tmp")
        pq.write_table(table, temporary, compression="zstd")
        os.replace(temporary, out_file)
    except OSError as error:
        raise DataError(f"cannot write {out_file}: {error}") from None
    return out_file
