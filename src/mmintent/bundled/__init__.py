"""The default model shipped inside the package: DIET-M with the code's default settings.

``mmintent predict`` and ``mmintent serve`` use it when no ``--model`` is given, so a new user
gets an answer right after installing. ``diet-m/`` is an ordinary model folder (format 3) plus
``bundle.json``: what it was trained on (the ALFRED annotations, the dataset's settings and
file hashes), its seed, its validation and test scores, and the code version that built it.
``scripts/build_bundled_model.py`` rebuilds it from the ALFRED annotations, the same bytes for
the same code on the same machine; ``mmintent.bundled.info.stale_settings`` lists where it no
longer has the code's default settings (a test fails then, so the folder is rebuilt whenever
the defaults change). ``speech-lm/`` beside it is the domain language model ``mmintent listen``
and ``/parse/audio`` use when a model folder has none of its own (``mmintent build-lm`` on the
same train split; the script writes it too).

This module holds only where the model is, so that any layer may import it; what describes a
model folder (``mmintent info``, ``--version``) is in ``mmintent.bundled.info``.
"""

from __future__ import annotations

from pathlib import Path

MODEL = "diet-m"  # the bundled model's name
SEED = 0  # its training seed (and the dataset's)
BUNDLED_DIR = Path(__file__).parent / MODEL
BUNDLE_FILE = "bundle.json"  # its provenance, beside the model folder's own files
# the domain language model for speech, built from the same train split by ``build-lm``
# (beside the model folder, not in it: ``listen`` and ``serve`` fall back to it for any model)
SPEECH_LM_DIR = Path(__file__).parent / "speech-lm"
