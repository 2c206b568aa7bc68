"""The dataset row and the source interface: one schema for every source, files that read
back validated, and a new source that is one class."""

from collections.abc import Iterator

import pandas as pd
import pyarrow.parquet as pq
import pytest

from mmintent.core import geometry
from mmintent.core.errors import DataError
from mmintent.data.conditions import Placement, RealScene, Room
from mmintent.data.dataset import build_dataset
from mmintent.data.rows import (
    COLUMN_NAMES,
    COLUMNS,
    SCHEMA,
    build_row,
    read_labelled_rows,
    rows_table,
    write_rows,
)
from mmintent.data.sources import DatasetSource, Skip, SourceAnnotation, SourceItem


def _placement(holding=False):
    return Placement(agent=(0.0, 0.0), heading_deg=90.0, target=(0.0, 0.3),
                     receptacle=(2.0, 0.0), holding=holding, condition="near_angled",
                     start_pose=False)


def test_every_column_has_a_type_and_a_meaning():
    assert tuple(c.name for c in COLUMNS) == COLUMN_NAMES == tuple(SCHEMA.names)
    assert all(c.meaning for c in COLUMNS)


def test_build_row_labels_by_the_geometry_of_its_own_positions():
    row = build_row("t:0:P:0", "Room1", "t", 0, "P", "pick up the book.", _placement(),
                    "Book", "Shelf", split="train")
    expected = geometry.scene_features((0.0, 0.0), 90.0, (0.0, 0.3), (2.0, 0.0), False)
    assert row.features == list(expected)
    assert row.actions == ["RotateAgent", "PickUpObject"]
    assert row.intent == "RotateAgent+PickUpObject"
    assert not row.multi_intent and not row.augmented
    multi = build_row("t:0:PG2:0", "Room1", "t", 0, "PG2", "x", _placement(), "Book", "Shelf")
    assert multi.multi_intent and multi.augmented


def test_written_rows_read_back_with_the_schema(tmp_path):
    rows = [build_row(f"t:0:{c}:0", "Room1", "t", 0, c, f"text {c}", _placement(), "Book",
                      "Shelf", split="train") for c in ("P", "G1P", "PG2U")]
    path = tmp_path / "train.parquet"
    digest = write_rows(rows, path)
    assert len(digest) == 64 and not list(tmp_path.glob(".*.tmp"))
    assert pq.read_schema(path).remove_metadata() == SCHEMA
    assert rows_table(rows).equals(pq.read_table(path))
    labelled = read_labelled_rows(path)
    assert labelled.texts == ["text P", "text G1P", "text PG2U"]
    assert labelled.features.shape == (3, 4)
    assert labelled.multi_intent.tolist() == [False, True, True]
    assert write_rows(rows, tmp_path / "again.parquet") == digest  # same rows, same bytes


def test_reading_refuses_a_bad_row_naming_file_column_and_row(tmp_path):
    rows = [build_row("t:0:P:0", "Room1", "t", 0, "P", "x", _placement(), "Book", "Shelf")]
    path = tmp_path / "bad.parquet"
    frame = pd.DataFrame([{c: getattr(rows[0], c) for c in COLUMN_NAMES}])
    frame.at[0, "features"] = [0.1, 2.0, 2.0, -5.0]
    frame.to_parquet(path)
    with pytest.raises(DataError, match=r"bad.parquet: column 'features', row 0 \(id 't:0:P:0'\): "
                                        r"bearing_deg must be in"):
        read_labelled_rows(path)


class _TwoRooms(DatasetSource):
    """A source of four hand-made trajectories in four rooms, one of them unusable."""

    name = "two-rooms"
    title = "hand-made rooms"

    def location(self) -> str:
        return "hand-made"

    def items(self, card, settings, progress) -> Iterator[SourceItem | Skip]:
        card.trajectories_found = 5
        texts = {c: f"words of {c}" for c in geometry.COMMANDS}
        for n in range(4):
            real = RealScene((0.0, 0.0), 0.0, (1.0, 1.0 + n), (3.0, 0.5), Room(-1, 5, -1, 6))
            yield SourceItem(path=f"room{n}", scene=f"Room{n}", trial_id=f"trial{n}",
                             target_type="Apple", receptacle_type="Fridge", real=real,
                             annotations=(SourceAnnotation(0, texts),
                                          SourceAnnotation(1, {}, "empty text: nothing said")))
        yield Skip("unreadable", "not JSON", "room9")


def test_a_new_source_is_one_class(tmp_path):
    card = build_dataset(_TwoRooms(), tmp_path, seed=3, progress=False,
                         fractions=(0.5, 0.25, 0.25))
    frames = {s: pd.read_parquet(tmp_path / f"{s}.parquet") for s in ("train", "valid", "test")}
    assert [len(f) for f in frames.values()] == [56, 28, 28]
    scenes = {scene for f in frames.values() for scene in f["scene"]}
    assert scenes == {f"Room{n}" for n in range(4)}
    assert card.source == "two-rooms" and card.trajectories_used == 4
    assert card.skipped_annotations == {"empty text": 4}
    assert card.skipped_trajectories == {"unreadable": 1}
    assert card.skipped_files == [{"path": "room9", "reason": "not JSON"}]
    assert "# Data card: hand-made rooms" in (tmp_path / "datacard.md").read_text()
    for frame in frames.values():
        for _, row in frame.iterrows():
            assert row["intent"] == "+".join(geometry.command_actions(row["command"],
                                                                      row["features"]))


def test_the_synthetic_source_goes_through_the_same_builder(tmp_path):
    from mmintent.cli import main
    from mmintent.data.sources.synthetic import write_synthetic_dataset

    folder = write_synthetic_dataset(tmp_path / "a", (5, 2, 2), seed=4)
    frames = {s: pd.read_parquet(folder / f"{s}.parquet") for s in ("train", "valid", "test")}
    assert [len(f) for f in frames.values()] == [140, 56, 56]
    assert tuple(frames["train"].columns) == COLUMN_NAMES
    again = write_synthetic_dataset(tmp_path / "b", (5, 2, 2), seed=4)
    for split in frames:
        first, second = folder / f"{split}.parquet", again / f"{split}.parquet"
        assert first.read_bytes() == second.read_bytes()
    assert main(["prepare", "--synthetic", "9", "--out", str(tmp_path / "c"), "--quiet"]) == 0
    assert "synthetic" in (tmp_path / "c" / "datacard.md").read_text()
