"""Offline speech: a spoken command to text on the robot's own CPU, tuned to this domain.

- ``audio``: reading and checking a 16 kHz mono 16-bit WAV;
- ``text``: the spoken-word form of a command and the word error rate;
- ``pronunciation``, ``ngram``, ``lm``: the domain language model built from a train split
  (``mmintent build-lm``);
- ``recognizer``: pocketsphinx with its US English acoustic model;
- ``listen``: recording -> transcript -> the same answer as for text (``mmintent listen``,
  ``POST /parse/audio``); ``capture``: the microphone;
- ``synthesis``, ``testset``: espeak-ng speech and the audio test set of the benchmark.

pocketsphinx comes with the ``speech`` extra (``pip install 'mmintent[speech]'``); the text
path of mmintent never imports this package.
"""
