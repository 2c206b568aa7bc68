"""The names table's coverage report over ALFRED's instructions."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from mmintent.data import name_coverage
from mmintent.data.object_names import ObjectNames

FIXTURES = Path(__file__).parent / "fixtures" / "alfred" / "json_2.1.0"


def test_fixture_report_counts_found_and_unmatched():
    coverage = name_coverage.measure(FIXTURES)
    assert coverage.trajectories > 5
    assert coverage.all_instructions > coverage.instructions - 1  # test split counted too
    mug = coverage.types["Mug"]
    assert mug.expected["pick"] > 0 and mug.found["pick"] == mug.expected["pick"]
    report = name_coverage.to_markdown(coverage, ObjectNames.load())
    assert "| Mug |" in report and "## Words that may name objects" in report


def test_a_poorer_table_finds_less_and_lists_the_missing_word():
    full = name_coverage.measure(FIXTURES)
    poor_names = ObjectNames({"Mug": ["coffee mug"], "CoffeeTable": ["coffee table"]})
    poor = name_coverage.measure(FIXTURES, poor_names)
    assert poor.types["Mug"].share() < full.types["Mug"].share()
    assert "mug" in poor.types["Mug"].unmatched_words
    assert poor.unknown_types  # the plans name types this table lacks


def test_cli_writes_the_report_and_exits_2_on_a_bad_folder(tmp_path, capsys):
    out = tmp_path / "report.md"
    assert name_coverage.main(["--alfred", str(FIXTURES), "--out", str(out)]) == 0
    assert out.read_text().startswith("# Object names")
    assert name_coverage.main(["--alfred", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("MMINTENT_ALFRED"), reason="needs $MMINTENT_ALFRED")
def test_real_annotations_picked_and_put_objects_are_named():
    """On the real annotations, the object picked up and the receptacle an object is put in
    are named in most of their instructions (the rest say "it" or describe the object)."""
    coverage = name_coverage.measure(Path(os.environ["MMINTENT_ALFRED"]))
    picked = sum(t.found["pick"] for t in coverage.types.values())
    picked_of = sum(t.expected["pick"] for t in coverage.types.values())
    put = sum(t.found["put"] for t in coverage.types.values())
    put_of = sum(t.expected["put"] for t in coverage.types.values())
    assert picked / picked_of >= 0.95
    assert put / put_of >= 0.88
    assert not coverage.unknown_types
