"""How a model is trained: ``TrainConfig``, read by the training loop and the batching."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class TrainConfig:
    """How a model is trained."""

    epochs: int = 30  # maximum number of epochs
    patience: int = 5  # stop after this many epochs without a better validation accuracy
    optimizer: str = "adam"  # "adam" (DIET) or "sgd" (plain SGD, the MLPs)
    learning_rate: float = 0.001  # step size [Rasa 0.001]
    final_learning_rate: float | None = None  # None: constant [Rasa]; else linear decay per
    # epoch from learning_rate to this at the last epoch
    batch_size_start: int = 64  # batch size of the first epoch [Rasa 64]
    batch_size_end: int = 256  # batch size of the last epoch, linear in between [Rasa 256]
    batch_strategy: str = "balanced"  # "balanced" (all intents in every batch), "shuffled",
    # or "texts" (whole texts with all their rows: the text encoder runs once per text)
    length_buckets: int = 16  # sort rows by text length within runs of this many batches
    eval_batch_size: int = 1024  # rows per batch when computing validation accuracy
    threads: int = 1  # torch threads while training (0: torch's setting); on a shared 2-core
    # machine one thread is several times faster than two that spin against other jobs
    # Augmentation (mmintent.training.augmentation); all 0: the train rows as they are
    augment_text_share: float = 0.0  # share of unique train texts replaced by a spoken variant
    augment_paraphrase: float = 0.0  # chance that a variant is re-worded as people speak
    augment_short: float = 0.0  # chance that a variant is a short spoken form of the command
    augment_word_errors: float = 0.0  # recogniser errors in a variant, share of its words
    augment_scene_share: float = 0.0  # share of train rows whose scene is perceived with noise
    augment_position_m: float = 0.0  # sigma of that noise on every position, metres
    augment_heading_deg: float = 0.0  # sigma of that noise on the agent's heading, degrees
    augment_unnamed_receptacle: float = 0.0  # share of the train rows naming no receptacle
    # whose receptacle is placed as the grounding places an unnamed one (training.unnamed_objects)
    augment_heard: float = 0.0  # share of the train texts in the data folder's heard.jsonl
    # (mmintent hear-train: the recogniser's transcripts of them) replaced by the transcript


# Settings added after runs were first recorded, with the value that gives the behaviour from
# before they existed (see ``mmintent.reproduction.reproduce.code_defaults``).
ADDED_TRAIN_SETTINGS: dict[str, Any] = {
    "augment_text_share": 0.0, "augment_paraphrase": 0.0, "augment_short": 0.0,
    "augment_word_errors": 0.0, "augment_scene_share": 0.0, "augment_position_m": 0.0,
    "augment_heading_deg": 0.0, "augment_unnamed_receptacle": 0.0, "augment_heard": 0.0,
}
