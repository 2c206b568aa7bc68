"""The repository speaks of its own files: code, tests, docs and reports cite the
repository's documents only, and reports carry no absolute path of the machine they ran on."""

import re
from pathlib import Path

from mmintent.reproduction import reproduce as rp

ROOT = Path(__file__).resolve().parents[1]
FOREIGN_DOCS = ("DATASET" + ".md", "MODELS" + ".md")  # specs that are not in the repository


def _text_files():
    for folder in ("src", "tests", "benchmarks", "docs", "reports"):
        for path in (ROOT / folder).rglob("*"):
            if path.is_file() and path.suffix in (".py", ".md", ".json", ".csv", ".toml"):
                yield path
    yield ROOT / "README.md"


def test_nothing_cites_documents_outside_the_repository():
    citing = [str(p.relative_to(ROOT)) for p in _text_files()
              if any(name in p.read_text(encoding="utf-8") for name in FOREIGN_DOCS)]
    assert citing == []


def test_cited_docs_exist():
    for path in _text_files():
        for cited in re.findall(r"\bdocs/[\w./-]+\.md", path.read_text(encoding="utf-8")):
            assert (ROOT / cited).is_file(), f"{path.relative_to(ROOT)} cites {cited}"


def test_reports_carry_no_absolute_paths():
    absolute = re.compile(r"(?<![\w.])/(?:work|home|tmp|root|Users|mnt)/")
    for path in (ROOT / "reports").rglob("*"):
        if path.is_file() and path.suffix in (".md", ".json", ".csv"):
            assert not absolute.search(path.read_text(encoding="utf-8")), path


def test_the_recorded_command_line_is_relative_and_complete(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    settings = rp.ReproduceSettings(seeds=3)
    line = rp.command_line(tmp_path.parent / "alfred", tmp_path / "runs" / "x", settings,
                           jobs=2, report_only=True)
    assert line == ("mmintent reproduce --alfred ../alfred --out runs/x --seeds 3 --jobs 2 "
                    "--report-only")
    assert rp.command_line(Path("data/a"), Path("out"), rp.quick_settings()) == \
        "mmintent reproduce --alfred data/a --out out --seeds 1 --quick"
