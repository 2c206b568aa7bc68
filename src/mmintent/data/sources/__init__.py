"""Where a dataset's annotations come from: a source yields them, one builder makes the rows.

A source (``alfred``: ALFRED trajectories; ``synthetic``: made-up rooms and commands) yields
``SourceItem`` objects: one environment's trajectory with its real positions and the texts of
its annotations. ``mmintent.data.dataset.build_dataset`` does the rest the same way for every
source: the 28 situated instances of each annotation (``mmintent.data.conditions``), the rows
(``mmintent.data.rows``), the environment-disjoint splits, the augmentation ratio, the Parquet
files and the data card. A new source is one new module here with one class.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

from mmintent.data.conditions import PlacementSettings, RealScene
from mmintent.data.datacard import DataCard
from mmintent.data.rooms import RealRoom


@dataclass(frozen=True)
class SourceAnnotation:
    """One annotation: the text of every command (H and the ten runs of segments), or why the
    annotation cannot be used."""

    index: int  # the annotation's index within its trajectory
    texts: Mapping[str, str]  # command -> its words; empty when ``problem`` is set
    problem: str | None = None  # "category: detail" of an unusable annotation, else None
    # command -> the entities of its text (``mmintent.data.mentions``, as row values)
    entities: Mapping[str, list[dict]] = field(default_factory=dict)
    # segment (H, G1, P, G2, U) -> the roles its instruction names, for the data card
    segment_roles: Mapping[str, tuple[str, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class SourceItem:
    """One trajectory of a source: where it happened, its real positions, its annotations."""

    path: str  # where it was read from (for the data card)
    scene: str  # the environment; a scene is never in two splits
    trial_id: str  # unique over the source
    target_type: str  # object type of the target, e.g. Book
    receptacle_type: str  # object type of the receptacle, e.g. Shelf
    real: RealScene  # the real positions the placements start from
    annotations: tuple[SourceAnnotation, ...]
    origin_type: str | None = None  # the receptacle the target lies on at the start
    room: RealRoom | None = None  # the trajectory's real room, where the source knows it


class Skip(Exception):
    """``count`` trajectories that cannot be used; ``category`` is the data card's reason,
    ``detail`` (when given) is listed in the card with ``path``."""

    def __init__(self, category: str, detail: str = "", path: str = "", count: int = 1):
        super().__init__(detail or category)
        self.category, self.detail, self.path, self.count = category, detail, path, count


class DatasetSource(ABC):
    """A source of annotations for ``build_dataset``."""

    name: str = ""  # short name, e.g. "alfred"
    title: str = ""  # what the data card's heading says the data is made from

    @abstractmethod
    def location(self) -> str:
        """Where the source reads from, for the data card (a folder, or a description)."""

    @abstractmethod
    def items(self, card: DataCard, settings: PlacementSettings,
              progress: bool) -> Iterator[SourceItem | Skip]:
        """Every trajectory in a fixed order: a ``SourceItem``, or a ``Skip`` saying why one
        cannot be used (the builder counts it). ``settings`` gives the room around the real
        positions; counts that only the source knows (files found, folders ignored) go into
        ``card``."""
