"""How well the names table covers ALFRED's instructions: the evidence the table is curated
against (``docs/object-names.md`` is this module's report).

Every instruction of a trajectory with a plan (every split that has one, every task type) is
aligned with its plan step, and the step says which object the words should name: the object
picked up (``PickupObject``), the receptacle (``PutObject``), the destination
(``GotoLocation``), the object heated, cooled, cleaned, sliced or switched on; the task
description should name the task's object and receptacle (``pddl_params``). For each type the
report gives the share of those instructions where a name of the type is found, and the words
most frequent in the instructions where none is. Over every split (the test splits too, which
have no plan), it lists the words that follow "the"/"a" and start no name: the objects people
name that the table may be missing.

    python -m mmintent.data.name_coverage --alfred ../shared/alfred/json_2.1.0 --out docs/object-names.md
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter, defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mmintent.data.alfred import (
    NO_OP, PLAN_SPLITS, TEST_SPLITS, Trajectory, find_trajectory_files, read_trajectory,
)
from mmintent.data.object_names import ObjectNames, default_names, token_spans
from mmintent.core.errors import DataError, MmintentError

STEP_KINDS = ("task", "pick", "put", "goto", "other")  # columns of the per-type table
_STEP_KIND = {"PickupObject": "pick", "PutObject": "put", "GotoLocation": "goto"}
_DETERMINERS = frozenset({"the", "a", "an"})
# Words that are no object: directions, motions, colours, sizes, positions, function words.
STOPWORDS = frozenset("""
a about above across after again against ahead all along an and another any are around as at
away back backwards be before behind below beneath beside between big black blue both bottom
brown by can carry center centre clear close closest corner down each edge end far few first
five floor for forward four from front get go gold golden gray green grey grab half hand
has have head here hold i in inside into is it its just large last left lower make middle more
move near nearest next now of off on one onto open opposite or other out over place put red
right room s same second side silver small so some step steps take that the them then there
these this those three through to top toward towards turn two under underneath up upper use
walk wall way white wooden yellow you your pick set drop go bring face facing leave place
gets stand standing sitting located sits area piece bit part purple pink orange dark light
""".split())
TOP_WORDS_PER_TYPE = 6  # unmatched words listed per type
TOP_WORDS = 40  # words listed in the overall tables


@dataclass
class TypeCoverage:
    """The instructions that should name one type, and in how many a name was found."""

    expected: Counter = field(default_factory=Counter)  # step kind -> instructions
    found: Counter = field(default_factory=Counter)  # step kind -> instructions naming it
    unmatched_words: Counter = field(default_factory=Counter)  # in instructions not naming it

    def share(self, kind: str | None = None) -> float | None:
        expected = sum(self.expected.values()) if kind is None else self.expected[kind]
        found = sum(self.found.values()) if kind is None else self.found[kind]
        return found / expected if expected else None


@dataclass
class Coverage:
    """The whole report."""

    alfred_dir: str
    trajectories: int = 0  # trajectories with a plan read
    instructions: int = 0  # instructions aligned with a plan step, plus task descriptions
    misaligned_annotations: int = 0  # annotations whose instructions do not match the plan
    types: dict[str, TypeCoverage] = field(default_factory=lambda: defaultdict(TypeCoverage))
    unknown_types: Counter = field(default_factory=Counter)  # types the table does not have
    all_instructions: int = 0  # every instruction of every split, test splits included
    unnamed_words: Counter = field(default_factory=Counter)  # after the/a/an, starting no name

    def overall(self) -> float | None:
        expected = sum(sum(t.expected.values()) for t in self.types.values())
        found = sum(sum(t.found.values()) for t in self.types.values())
        return found / expected if expected else None


def measure(alfred_dir: Path, names: ObjectNames | None = None) -> Coverage:
    """The coverage of ``names`` (the package's table by default) over ``alfred_dir`` (the
    ``json_2.1.0`` folder)."""
    names = names or default_names()
    coverage = Coverage(str(alfred_dir))
    lower_types = {t.lower(): t for t in names.types}
    for trajectory in _trajectories(Path(alfred_dir)):
        for ann in trajectory.annotations:
            for text in (ann.task_desc, *ann.high_descs):
                _count_unnamed(text, names, coverage)
        if trajectory.plan is None:
            continue
        coverage.trajectories += 1
        steps = [step for step in trajectory.plan if step.action != NO_OP]
        task_types = _task_types(trajectory)
        for ann in trajectory.annotations:
            expected = [("task", task_types, ann.task_desc)]
            if len(ann.high_descs) == len(steps):
                expected += [(_STEP_KIND.get(step.action, "other"),
                              _step_types(step, lower_types), text)
                             for step, text in zip(steps, ann.high_descs)]
            else:
                coverage.misaligned_annotations += 1
            for kind, object_types, text in expected:
                coverage.instructions += 1
                _count(kind, object_types, text, names, coverage)
    if coverage.trajectories == 0:
        raise DataError(f"{alfred_dir}: no trajectory with a plan")
    return coverage


def _trajectories(alfred_dir: Path) -> Iterator[Trajectory]:
    if not alfred_dir.is_dir():
        raise DataError(f"ALFRED folder {alfred_dir} does not exist or is not a folder")
    if (alfred_dir / "json_2.1.0").is_dir():
        alfred_dir = alfred_dir / "json_2.1.0"
    for split in PLAN_SPLITS + TEST_SPLITS:
        for path in find_trajectory_files(alfred_dir / split):
            try:
                yield read_trajectory(path, split)
            except DataError:
                continue  # prepare reports unreadable files; here they only lack evidence


def _task_types(trajectory: Trajectory) -> list[str]:
    params = trajectory.pddl_params
    found = []
    target = params.get("object_target")
    if isinstance(target, str) and target:
        found.append(target + "Sliced" if params.get("object_sliced") else target)
    for key in ("mrecep_target", "parent_target", "toggle_target"):
        value = params.get(key)
        if isinstance(value, str) and value:
            found.append(value)
    return found


def _step_types(step, lower_types: dict[str, str]) -> list[str]:
    if step.action == "GotoLocation":
        destination = step.args[0] if step.args else ""
        return [lower_types.get(destination.lower(), destination)] if destination else []
    if step.action == "PutObject":
        return [step.receptacle_id.kind] if step.receptacle_id else []
    return [step.object_id.kind] if step.object_id else []


def _count(kind: str, object_types: list[str], text: str, names: ObjectNames,
           coverage: Coverage) -> None:
    mentions = names.find(text)
    named = {t for m in mentions for t in m.types}
    covered = {i for m in mentions for i in range(m.token_start, m.token_end)}
    words = [w for i, (w, _, _) in enumerate(token_spans(text))
             if i not in covered and w.isalpha() and w not in STOPWORDS]
    for object_type in object_types:
        if object_type not in names.names_:
            coverage.unknown_types[object_type] += 1
            continue
        entry = coverage.types[object_type]
        entry.expected[kind] += 1
        if object_type in named:
            entry.found[kind] += 1
        else:
            entry.unmatched_words.update(list(dict.fromkeys(words)))  # once per instruction


def _count_unnamed(text: str, names: ObjectNames, coverage: Coverage) -> None:
    coverage.all_instructions += 1
    tokens = token_spans(text)
    starts = {m.token_start for m in names.find(text)}
    for i in range(1, len(tokens)):
        word = tokens[i][0]
        if (tokens[i - 1][0] in _DETERMINERS and i not in starts and word.isalpha()
                and word not in STOPWORDS):
            coverage.unnamed_words[word] += 1


def _most_common(counts: Counter, n: int) -> list[tuple[str, int]]:
    """The ``n`` most frequent words, ties in alphabetical order (the report is the same on
    every run)."""
    return sorted(counts.items(), key=lambda item: (-item[1], item[0]))[:n]


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def to_markdown(coverage: Coverage, names: ObjectNames) -> str:
    """The report as a Markdown page."""
    lines = [
        "# Object names: coverage of ALFRED's instructions",
        "",
        "The names table `src/mmintent/data/object_names.json` lists each ALFRED object type's "
        "everyday names. It is curated by hand against this report, which "
        "`python -m mmintent.data.name_coverage --alfred DIR --out docs/object-names.md` "
        "writes from the ALFRED annotations (`json_2.1.0`, every split, every task type).",
        "",
        "Each instruction of a trajectory with a plan is aligned with its plan step, and the "
        "step says which object the words should name: the object picked up (*pick*), the "
        "receptacle it is put in (*put*), the destination (*goto*), the object heated, "
        "cooled, cleaned, sliced or switched on (*other*); each task description should name "
        "the task's object and receptacle (*task*). A type counts as found where a name of "
        "it is found (the longest name at each word; a name of several types counts for "
        "each). An instruction may rightly not name its object (\"pick it up\", \"turn "
        "around and walk to the wall\"), so 100 % is not the aim: the unmatched words show "
        "what people call a type that the table lacks.",
        "",
        f"- Trajectories with a plan: {coverage.trajectories:,}; instructions checked: "
        f"{coverage.instructions:,} (annotations whose instructions do not match their plan "
        f"step for step, only their task description: {coverage.misaligned_annotations:,}).",
        f"- A name of the expected type found in {_pct(coverage.overall())} % of expected "
        "mentions.",
        f"- Types in the table: {len(names.types)}; types the plans name that the table "
        f"lacks: {', '.join(sorted(coverage.unknown_types)) or 'none'}.",
        "",
        "## Per type",
        "",
        "Share (%) of the instructions that should name the type where a name of it is found, "
        "per kind of instruction (in brackets: how many), and the words most frequent in "
        "those where it is not (the number of such instructions holding the word).",
        "",
        "| type | instructions | found % | task | pick | put | goto | other | "
        "most frequent words where not found |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    ordered = sorted(coverage.types.items(),
                     key=lambda item: (-sum(item[1].expected.values()), item[0]))
    for object_type, entry in ordered:
        cells = []
        for kind in STEP_KINDS:
            n = entry.expected[kind]
            cells.append(f"{_pct(entry.share(kind))} ({n})" if n else "")
        words = ", ".join(f"{w} {n}" for w, n in
                          _most_common(entry.unmatched_words, TOP_WORDS_PER_TYPE))
        lines.append(f"| {object_type} | {sum(entry.expected.values()):,} | "
                     f"{_pct(entry.share())} | {' | '.join(cells)} | {words} |")
    missing = [t for t in names.types if t not in coverage.types]
    lines += [
        "",
        "Types in the table that no instruction should name (they appear in the rooms, not "
        f"in the tasks): {', '.join(missing) or 'none'}.",
        "",
        "## Words that may name objects the table lacks",
        "",
        f"Over all {coverage.all_instructions:,} instructions of every split (the test splits "
        "too), the words after *the*, *a* or *an* that start no name, most frequent first "
        "(directions, colours, sizes and function words left out). Some name objects that "
        "are not ALFRED types (landmarks such as the stove's knobs or a window), which the "
        "table leaves out.",
        "",
        "| word | count |",
        "|---|---:|",
    ]
    lines += [f"| {w} | {n:,} |" for w, n in _most_common(coverage.unnamed_words, TOP_WORDS)]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mmintent.data.name_coverage",
        description="How well the object names table covers ALFRED's instructions.")
    parser.add_argument("--alfred", type=Path, required=True, help="the json_2.1.0 folder")
    parser.add_argument("--names", type=Path, default=None,
                        help="a names table to check (default: the package's own)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the Markdown report here (default: print it)")
    args = parser.parse_args(argv)
    try:
        names = ObjectNames.load(args.names)
        report = to_markdown(measure(args.alfred, names), names)
        if args.out is None:
            sys.stdout.write(report)
        else:
            args.out.write_text(report, encoding="utf-8")
            print(f"wrote {args.out}", file=sys.stderr)
    except MmintentError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"error: cannot write {args.out}: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
