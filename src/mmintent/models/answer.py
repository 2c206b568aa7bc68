"""The answer path: ``IntentClassifier.predict`` without torch and without spaCy.

A new process answers its first command in a fraction of the time it takes to import torch
(about 1.2 s) and spaCy (about 1 s more). For DIET and DIET-M, the classifier's ``predict``
runs ``NumpyDIET`` (``mmintent.models.numpy_diet``) on features whose dense token vectors come
from ``NumpyTok2Vec`` (``mmintent.models.tok2vec``), both computed as the torch model and the
spaCy pipeline compute them, and the out-of-scope detector is NumPy too; where ONNX Runtime is
installed, the encoder's and tok2vec's layers run as compiled graphs of the same weights
(``mmintent.models.compiled``; ``MMINTENT_ANSWER_PATH=numpy`` keeps them in NumPy).
Everything else -- ``predict_batch``, ``scores``, training, evaluation, calibration, the
paper's reproduction -- keeps the torch model and spaCy, so its numbers are those of before;
the two paths agree on every intent and to 1e-5 on every confidence (tests on real model
folders).

There is no answer path (``answer_path`` gives None, and ``predict`` uses torch) for the MLPs
and the majority baseline, and where the installed spaCy package is not the architecture
``NumpyTok2Vec`` reproduces; ``MMINTENT_ANSWER_PATH=torch`` turns it off.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mmintent.models import compiled
from mmintent.models.features import TextFeaturizer
from mmintent.models.numpy_diet import NumpyDIET

DIET_MODULE = "mmintent.models.diet:DIET"
# "torch": predict with the torch model and spaCy; "numpy": the answer path's encoder layers in
# NumPy, not compiled (``mmintent.models.compiled``)
SWITCH = "MMINTENT_ANSWER_PATH"


@dataclass
class AnswerPath:
    """What ``predict`` runs: the NumPy model and a featurizer with NumPy dense vectors."""

    model: NumpyDIET
    featurizer: TextFeaturizer
    _blas: list[Any] | None = field(default=None, repr=False)

    @property
    def runtime(self) -> str:
        """What runs the encoder: ``onnxruntime`` (``mmintent.models.compiled``) or ``numpy``."""
        return "onnxruntime" if self.model.compiled is not None else "numpy"

    @contextmanager
    def one_thread(self) -> Iterator[None]:
        """Run the block with one BLAS thread, then restore the setting (as the torch path
        runs with one torch thread: one command is far too small to gain from more, and on a
        busy machine the threads' spinning costs several times the work)."""
        if self._blas is None:
            self._blas = _blas_libraries()
        previous = [lib.get_num_threads() for lib in self._blas]
        if all(count == 1 for count in previous):
            yield
            return
        for lib in self._blas:
            lib.set_num_threads(1)
        try:
            yield
        finally:
            for lib, count in zip(self._blas, previous):
                lib.set_num_threads(count)


def single_blas_thread() -> None:
    """Give every BLAS library NumPy has loaded one thread, for the whole process (``mmintent
    serve`` does, as it does for torch). ``AnswerPath.one_thread`` sets one thread around each
    call and restores the count after. That holds in the thread that first ran the model, but
    with NumPy's OpenBLAS (0.3.31) a second thread running it afterwards got no benefit:
    its commands cost about 10 times the CPU (36 ms instead of 3 in a room), as slow as
    OpenBLAS's two-thread products of that size are on 2 busy cores. With one thread from
    the start ``one_thread`` has nothing to change, in any thread."""
    for lib in _blas_libraries():
        lib.set_num_threads(1)


def _blas_libraries() -> list[Any]:
    """The BLAS libraries NumPy has loaded (threadpoolctl), whose thread count can be set."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return []
    return [lib for lib in ThreadpoolController().lib_controllers if lib.user_api == "blas"]


def answer_path(module_path: str, model_config: dict[str, Any], featurizer: TextFeaturizer,
                state: dict[str, np.ndarray]) -> AnswerPath | None:
    """The answer path of a model (its registry ``module_path``, settings and dense state
    dict), or None where it has none."""
    switch = os.environ.get(SWITCH, "").strip().lower()
    if module_path != DIET_MODULE or switch == "torch":
        return None
    model = NumpyDIET(model_config, state)
    tok2vec = None
    if featurizer.config.dense:
        from mmintent.models.tok2vec import load

        tok2vec = load(featurizer.config.spacy_model)
        if tok2vec is None or tok2vec.width != featurizer.dense_dim:
            return None
    if switch != "numpy" and compiled.available():
        model.compiled = compiled.Compiled(compiled.encoder_graph(model))
        if tok2vec is not None:
            tok2vec.compiled = compiled.Compiled(compiled.tok2vec_graph(tok2vec))
    return AnswerPath(model, featurizer.with_tok2vec(tok2vec))
