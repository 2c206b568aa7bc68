"""The data card of a build: what went in, what came out, what was skipped and why, and how
the intent shares compare with the paper's Table 5. Written as ``datacard.json`` and
``datacard.md`` beside the Parquet files.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mmintent.core.intents import INTENTS
from mmintent.data.conditions import PlacementSettings

# The paper's Table 5 (appendix): share of each intent, in percent, in INTENTS order.
PAPER_SHARES_PCT: dict[str, tuple[float, ...]] = {
    "train": (14.3, 3.5, 3.5, 7.2, 3.5, 7.1, 3.5, 3.6, 3.6, 7.1, 7.0, 7.3, 3.6, 3.6, 14.2, 7.2),
    "valid": (14.3, 3.7, 3.6, 7.1, 3.6, 7.1, 3.6, 3.4, 3.5, 7.1, 6.9, 7.1, 3.5, 3.6, 14.3, 7.4),
    "test": (14.3, 3.5, 3.5, 7.2, 3.6, 7.1, 3.6, 3.7, 3.6, 7.1, 7.2, 7.2, 3.5, 3.6, 14.2, 7.0),
}
# The paper's Table 2: commands per split.
PAPER_TOTALS: dict[str, int] = {"train": 104_669, "valid": 24_612, "test": 25_109}
# A split of another name (``--single-split``) is compared with the paper's test split.
FALLBACK_PAPER_SPLIT = "test"


@dataclass
class SplitStats:
    """What one split holds."""

    name: str  # train, valid, test, or the name given to --single-split
    instances: int  # rows
    annotations: int  # ALFRED annotations that contributed rows
    trajectories: int  # ALFRED trajectories that contributed rows
    multi_intent: int  # rows of multi-intent commands (G1P ... G1PG2U)
    scenes: list[str]  # the floor plans in this split, sorted
    intent_counts: dict[str, int]  # rows per intent, every one of the 16 intents
    entity_rows: dict[str, int] = field(default_factory=dict)  # role -> rows naming it

    def shares_pct(self) -> dict[str, float]:
        return {
            intent: 100.0 * count / self.instances if self.instances else 0.0
            for intent, count in self.intent_counts.items()
        }

    def paper_shares_pct(self) -> dict[str, float]:
        column = PAPER_SHARES_PCT.get(self.name, PAPER_SHARES_PCT[FALLBACK_PAPER_SPLIT])
        return dict(zip(INTENTS, column, strict=True))

    def max_deviation_pp(self) -> float:
        """The largest |share - Table 5 share| over the 16 intents, in percentage points."""
        paper = self.paper_shares_pct()
        return max(abs(share - paper[intent]) for intent, share in self.shares_pct().items())


@dataclass
class DataCard:
    """Everything about one ``mmintent prepare`` build."""

    alfred_dir: str  # where the source read from: the ALFRED folder, or the synthetic set
    out_dir: str  # where the files were written
    seed: int  # the seed of every random choice
    augment_pct: float  # percent of train annotations that give multi-intent commands
    single_split: str | None  # the one split written, or None for train/valid/test
    settings: dict[str, Any]  # PlacementSettings: R, the field of action, margins, room
    splits: list[SplitStats]  # in file order
    files: dict[str, str]  # file name -> SHA-256 of its bytes
    trajectories_found: int  # traj_data.json files found (test splits included)
    trajectories_used: int  # trajectories that gave rows
    annotations_used: int  # annotations that gave rows (before the augmentation choice)
    built_instances: int  # rows built, before dropping the non-augmented multi-intent ones
    written_instances: int  # rows written over all splits
    start_pose_instances: int  # written rows whose agent is at its real ALFRED start pose
    build_seconds: float  # wall-clock time of the build (the only field that varies per run)
    skipped_trajectories: dict[str, int] = field(default_factory=dict)  # reason -> count
    skipped_files: list[dict[str, str]] = field(default_factory=list)  # path, reason
    other_task_types: dict[str, int] = field(default_factory=dict)  # task type -> count
    no_plan: dict[str, int] = field(default_factory=dict)  # split -> trajectories without a plan
    plan_shapes: dict[str, int] = field(default_factory=dict)  # skipped plan -> count
    skipped_annotations: dict[str, int] = field(default_factory=dict)  # reason -> count
    skipped_annotation_list: list[dict[str, Any]] = field(default_factory=list)  # path, ann, why
    ignored_folders: list[str] = field(default_factory=list)  # not ALFRED splits, not read
    notes: list[str] = field(default_factory=list)  # decisions worth knowing about the build
    source: str = "alfred"  # the source's name (mmintent.data.sources)
    title: str = "situated pick-and-place intents from ALFRED"  # what the data is made from
    builder_version: int = 0  # mmintent.data.dataset.BUILDER_VERSION of the code that built it
    out_of_scope: dict[str, Any] = field(default_factory=dict)  # mmintent.data.out_of_scope's
    # section: rows per split, source and category (empty when not built)
    # segment (H, G1, P, G2, U) -> {"instructions": annotations used, role: how many of those
    # instructions name the role}, over the annotations that gave rows
    entity_segments: dict[str, dict[str, int]] = field(default_factory=dict)
    rooms: dict[str, Any] = field(default_factory=dict)  # data.rooms.room_stats of rooms.parquet
    room_evidence_unreadable: int = 0  # other task types' files that could not be read

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        del data["out_dir"]  # the card lives in the folder it describes; it may be moved
        if not data["out_of_scope"]:
            del data["out_of_scope"]  # a build without it has the card it always had
        for stats, entry in zip(self.splits, data["splits"], strict=True):
            paper = stats.paper_shares_pct()
            entry["share_of_instances_pct"] = self.share_pct(stats)
            entry["paper_commands"] = PAPER_TOTALS.get(stats.name)
            entry["intents"] = {
                intent: {
                    "count": stats.intent_counts[intent],
                    "share_pct": round(share, 4),
                    "paper_share_pct": paper[intent],
                    "deviation_pp": round(share - paper[intent], 4),
                }
                for intent, share in stats.shares_pct().items()
            }
            entry["max_deviation_pp"] = round(stats.max_deviation_pp(), 4)
            del entry["intent_counts"]
        return data

    def share_pct(self, stats: SplitStats) -> float:
        """The split's share of all written instances, in percent."""
        return 100.0 * stats.instances / self.written_instances if self.written_instances else 0.0

    def write(self, out_dir: Path) -> None:
        """Write ``datacard.json`` and ``datacard.md`` into ``out_dir``."""
        (out_dir / "datacard.json").write_text(
            json.dumps(self.to_dict(), indent=2, sort_keys=False) + "\n", encoding="utf-8")
        (out_dir / "datacard.md").write_text(self.to_markdown(), encoding="utf-8")

    def summary(self) -> str:
        """A few lines for the terminal."""
        lines = [
            f"built {self.written_instances:,} instances from {self.trajectories_used:,} "
            f"trajectories ({self.annotations_used:,} annotations) in {self.build_seconds:.1f} s "
            f"(seed {self.seed}, augment {self.augment_pct:g} %)",
        ]
        for stats in self.splits:
            share = self.share_pct(stats)
            lines.append(
                f"  {stats.name:>6}: {stats.instances:>7,} instances ({share:4.1f} %), "
                f"{len(stats.scenes):>3} scenes, {stats.multi_intent:,} multi-intent, "
                f"max deviation from Table 5 {stats.max_deviation_pp():.2f} pp")
        skipped = sum(self.skipped_trajectories.values())
        if skipped:
            reasons = ", ".join(f"{reason}: {n}" for reason, n in self.skipped_trajectories.items())
            lines.append(f"  skipped {skipped:,} trajectories ({reasons})")
        for entry in self.skipped_files[:5]:
            lines.append(f"    {entry['path']}: {entry['reason']}")
        if len(self.skipped_files) > 5:
            lines.append(f"    ... and {len(self.skipped_files) - 5} more (see datacard.md)")
        if self.skipped_annotations:
            reasons = ", ".join(f"{reason}: {n}" for reason, n in self.skipped_annotations.items())
            lines.append(f"  skipped {sum(self.skipped_annotations.values()):,} annotations "
                         f"({reasons})")
        for name, split in self.out_of_scope.get("splits", {}).items():
            lines.append(f"  out of scope {name:>6}: {split['rows']:>7,} rows "
                         f"({split['unique_texts']:,} unique texts, {split['scenes']} scenes)")
        files = [*self.files, *self.out_of_scope.get("files", {})]
        lines.append(f"  wrote {', '.join(files)} and datacard.json, datacard.md "
                     f"to {self.out_dir}")
        return "\n".join(lines)

    def to_markdown(self) -> str:
        settings = self.settings
        out = [
            f"# Data card: {self.title}", "",
            f"- source: `{self.alfred_dir}`",
            f"- builder version: {self.builder_version}",
            f"- seed: {self.seed}; augmentation ratio: {self.augment_pct:g} % of the train "
            "annotations give multi-intent commands (valid, test and other splits are complete)",
            f"- reach R = {settings['reach_m']} m, field of action "
            f"{settings['field_of_action_deg']} degrees; sampled distances stay "
            f"{settings['margin_m']} m and bearings {settings['margin_deg']} degrees away from "
            "these boundaries",
            f"- built {self.built_instances:,} instances, wrote {self.written_instances:,} "
            f"({self.start_pose_instances:,} at the real ALFRED start pose) from "
            f"{self.trajectories_used:,} trajectories and {self.annotations_used:,} annotations "
            f"in {self.build_seconds:.1f} s",
            "", "## Splits", "",
            "| split | instances | share | paper (Table 2) | annotations | trajectories "
            "| multi-intent | scenes | max deviation from Table 5 |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for stats in self.splits:
            share = self.share_pct(stats)
            paper = PAPER_TOTALS.get(stats.name)
            out.append(
                f"| {stats.name} | {stats.instances:,} | {share:.1f} % | "
                f"{f'{paper:,}' if paper else '-'} | {stats.annotations:,} | "
                f"{stats.trajectories:,} | {stats.multi_intent:,} | {len(stats.scenes)} | "
                f"{stats.max_deviation_pp():.2f} pp |")
        out += ["", "## Intents per split against the paper's Table 5", "",
                "| intent | " + " | ".join(f"{s.name} | {s.name} % | Table 5 %"
                                            for s in self.splits) + " |",
                "|---|" + "---:|---:|---:|" * len(self.splits)]
        for intent in INTENTS:
            cells = []
            for stats in self.splits:
                cells.append(f"{stats.intent_counts[intent]:,} | {stats.shares_pct()[intent]:.2f} "
                             f"| {stats.paper_shares_pct()[intent]:.1f}")
            out.append(f"| {intent} | " + " | ".join(cells) + " |")
        out += ["", "## Scenes per split", ""]
        for stats in self.splits:
            out.append(f"- {stats.name} ({len(stats.scenes)}): {', '.join(stats.scenes)}")
        out += ["", "## Skipped", "", f"Trajectory files found: {self.trajectories_found:,}.", ""]
        out += _counts_table("trajectories skipped", self.skipped_trajectories)
        out += _counts_table("test splits and others without a plan", self.no_plan)
        out += _counts_table("other task types", self.other_task_types)
        out += _counts_table("pick_and_place_simple plans of another shape", self.plan_shapes)
        out += _counts_table("annotations skipped", self.skipped_annotations)
        if self.skipped_files:
            out += ["Unusable trajectory files:", ""]
            out += [f"- `{entry['path']}`: {entry['reason']}" for entry in self.skipped_files]
            out.append("")
        if self.skipped_annotation_list:
            out += ["Skipped annotations:", ""]
            out += [f"- `{entry['path']}` annotation {entry['ann_idx']}: {entry['reason']}"
                    for entry in self.skipped_annotation_list]
            out.append("")
        if self.ignored_folders:
            out += ["Folders that are not ALFRED splits (not read): "
                    + ", ".join(f"`{name}`" for name in self.ignored_folders), ""]
        from mmintent.data.out_of_scope import markdown_section

        out += markdown_section(self.out_of_scope)
        out += self._entities_markdown()
        out += self._rooms_markdown()
        if self.notes:
            out += ["## Notes", ""] + [f"- {note}" for note in self.notes] + [""]
        out += ["## Files", ""] + [f"- `{name}`: sha256 `{digest}`"
                                   for name, digest in self.files.items()] + [""]
        return "\n".join(out)


    def _rooms_markdown(self) -> list[str]:
        rooms = self.rooms
        if not rooms:
            return []
        out = ["## Rooms", "",
               f"`rooms.parquet` holds the real room of each of the {rooms['rooms']:,} "
               "trajectories: its movable objects (`scene.object_poses`) and the receptacles its "
               "floor plan's plans name (every task type), "
               f"{rooms['objects_min']} to {rooms['objects_max']} objects (median "
               f"{rooms['objects_median']}). The rows' `target_id`, `receptacle_id` and "
               "`origin_id` are ids in it.", "",
               "| object | located in its room | of a type with several objects there |",
               "|---|---:|---:|"]
        for role in ("target", "receptacle", "origin"):
            located, several = rooms[f"{role}_located"], rooms[f"{role}_several_of_type"]
            share = f" ({100 * several / located:.1f} %)" if located else ""
            out.append(f"| {role} | {located:,} | {several:,}{share} |")
        if self.room_evidence_unreadable:
            out.append(f"\nUnreadable files of other task types (no room evidence): "
                       f"{self.room_evidence_unreadable:,}.")
        return out + [""]

    def _entities_markdown(self) -> list[str]:
        if not self.entity_segments:
            return []
        out = ["## Entities", "",
               "Mentions of the target, the receptacle and the target's origin (the receptacle "
               "it lies on at the start), found by the object names table in each instruction "
               "with the types of the annotation's plan (column `entities`). Share of the "
               "instructions of each segment that name each role it is about:", "",
               "| segment | instructions | target | receptacle | origin |",
               "|---|---:|---:|---:|---:|"]
        for segment in ("H", "G1", "P", "G2", "U"):
            counts = self.entity_segments.get(segment)
            if not counts:
                continue
            n = counts["instructions"]
            cells = [f"{100 * counts[role] / n:.1f} %" if role in counts and n else "-"
                     for role in ("target", "receptacle", "origin")]
            out.append(f"| {segment} | {n:,} | " + " | ".join(cells) + " |")
        out += ["", "Rows whose text names each role, per split:", "",
                "| split | rows | target | receptacle | origin |", "|---|---:|---:|---:|---:|"]
        for stats in self.splits:
            cells = [f"{100 * stats.entity_rows.get(role, 0) / stats.instances:.1f} %"
                     if stats.instances else "-" for role in ("target", "receptacle", "origin")]
            out.append(f"| {stats.name} | {stats.instances:,} | " + " | ".join(cells) + " |")
        return out + [""]


def build_notes(settings: PlacementSettings) -> list[str]:
    """How the open points of the recipe (docs/dataset.md) were decided, for the data card."""
    return [
        f"Sampled distances stay {settings.margin_m} m away from R and sampled bearings "
        f"{settings.margin_deg} degrees away from {settings.field_of_action_deg:g} degrees, so a "
        "label recomputed from the stored positions cannot flip by rounding; real ALFRED "
        "positions are used only where they meet their condition with the same margin.",
        "far (not holding) is the real start pose where the target is farther than R plus the "
        "margin, else sampled; with the target held it is always sampled, and so is the second "
        "far of H.",
        "random is near_facing, near_angled or far with equal chance, and for the not-holding "
        "commands also recep_near or recep_far with equal chance.",
        "P, PG2, PG2U and the holding commands keep the target and the receptacle at their "
        "ALFRED positions; H (and random) move the target next to the receptacle for recep_near, "
        "and away from it for recep_far where the real ones are near.",
        f"Positions stay inside the box of the scene's known positions (start pose, object poses, "
        f"target, receptacle, GotoLocation destinations) grown by {settings.room_pad_m} m and "
        f"widened to at least {settings.min_room_side_m} m; a far distance is cut to where its "
        f"direction leaves the box. The agent stays {settings.min_clearance_m} m from the "
        "receptacle.",
        "Command text: in each piece whitespace runs become one space, the piece is stripped and "
        "gets a final '.' unless it ends with punctuation; pieces are joined with single spaces.",
        "Scenes are assigned to splits on the complete instance counts, so the augmentation ratio "
        "changes train only; it applies to the split named train (with --single-split too). "
        "Below 100 % the train shares differ from Table 5 by design.",
        "Trajectories in task folders of another task type (the official layout names the type "
        "in the folder) give no rows; they are read only for the receptacles their plans name "
        "(the rooms). The test splits are counted without being read.",
        "Two builds with the same source and settings give byte-identical Parquet files; of the "
        "card only build_seconds differs.",
    ]


def _counts_table(title: str, counts: dict[str, int]) -> list[str]:
    if not counts:
        return []
    rows = [f"| {title} | count |", "|---|---:|"]
    rows += [f"| {key} | {count:,} |" for key, count in counts.items()]
    return rows + [""]
