"""Shared fixtures: a tiny dataset of the synthetic source (``mmintent.data.sources.synthetic``),
built by the same builder, rows and labels as the ALFRED dataset, so tests need no ALFRED."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import torch
from hypothesis import settings

from mmintent.data.sources.synthetic import write_synthetic_dataset

# No property test has a time limit: a wall-clock deadline fails on a loaded machine without
# saying anything about the code (timings are measured by benchmarks/, never asserted here).
settings.register_profile("mmintent", deadline=None)
settings.load_profile("mmintent")


@pytest.fixture(scope="session", autouse=True)
def one_torch_thread():
    """Tests run on a shared machine: one thread avoids spinning against other jobs."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def tiny_data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with train/valid/test.parquet: 12 / 4 / 4 synthetic annotations (28 rows each)."""
    return write_synthetic_dataset(tmp_path_factory.mktemp("tiny_data"), (12, 4, 4), seed=1)


@pytest.fixture(scope="session")
def tiny_frames(tiny_data_dir: Path) -> dict[str, pd.DataFrame]:
    """The tiny dataset's splits as data frames."""
    return {split: pd.read_parquet(tiny_data_dir / f"{split}.parquet")
            for split in ("train", "valid", "test")}
