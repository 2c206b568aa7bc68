"""A real model with a real domain language model for the speech tests, and real spoken
commands: espeak-ng speaks them during the test run (nothing recorded is committed).

``speech_model_dir`` copies the session's trained MLP-M (``service_model``) and builds the
domain language model of its synthetic train split into its ``speech-lm/``, where ``listen``
and ``serve`` find it. Imported by test_speech_listen.py and test_speech_server.py.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from service_model import service_model_dir

_BUILT: dict[str, Path] = {}


def _missing() -> str:
    for tool in ("espeak-ng", "sox"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (apt-get install {tool})"
    try:
        import pocketsphinx  # noqa: F401
    except ImportError:
        return "pocketsphinx is not installed (pip install 'mmintent[speech]')"
    return ""


needs_speech = pytest.mark.skipif(bool(_missing()), reason=_missing() or "speech tools present")


def speech_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A model folder with its own speech-lm/ (built on first use, a second or two)."""
    from mmintent.speech.lm import build_language_model

    if "model" not in _BUILT:
        source = service_model_dir(tmp_path_factory)
        folder = tmp_path_factory.mktemp("speech_model") / "model"
        shutil.copytree(source, folder)
        build_language_model(source.parent / "data", folder / "speech-lm")
        _BUILT["model"] = folder
    return _BUILT["model"]


def spoken_wav(text: str, path: Path) -> Path:
    """``text`` said by espeak-ng (a US English voice) into a 16 kHz mono WAV at ``path``."""
    from mmintent.speech.audio import wav_bytes
    from mmintent.speech.synthesis import Voice, speak

    path.write_bytes(wav_bytes(speak(text, Voice("en-us", 150)).pcm))
    return path
