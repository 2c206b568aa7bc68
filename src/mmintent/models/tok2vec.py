"""spaCy's tok2vec in NumPy: the dense token vectors of DIET and DIET-M without loading spaCy.

The dense features are the output of the spaCy pipeline's ``tok2vec`` component on our own
tokens (``TextFeaturizer``). They are context-dependent: ``spacy.Tok2Vec.v2`` embeds each token
from its own string (``spacy.MultiHashEmbed.v2``: hashed NORM, PREFIX, SUFFIX, SHAPE, SPACY and
IS_SPACE rows, concatenated, Maxout and LayerNorm), then ``spacy.MaxoutWindowEncoder.v2`` mixes
each token with its neighbours (``depth`` residual layers of a window of one token on each
side, Maxout and LayerNorm), so a token's vector depends on the four tokens either side of it.
A table of vectors per word would be wrong; this module computes the same thing as spaCy:

- the token's attribute values as spaCy's vocabulary gives them (NORM from the package's
  ``lexeme_norm`` table, else the lower-cased word; PREFIX the first character, SUFFIX the last
  three, SHAPE spaCy's ``word_shape``; SPACY 1, since the docs are built from words with their
  default trailing space; IS_SPACE 0), each as spaCy's string id (MurmurHash64A of the UTF-8
  bytes, seed 1, or the id of one of spaCy's reserved strings, ``resources/spacy_symbols.json``);
- thinc's ``HashEmbed``: four 32-bit keys per id (thinc's MurmurHash3 of the 64-bit id with the
  layer's seed), modulo the table's rows, the rows summed;
- the Maxout / LayerNorm / window layers with the package's weights, read from its
  ``tok2vec/model`` file (thinc's msgpack serialisation) and the sequence padded with as many
  zero rows on each side as thinc pads it (``with_array(pad=...)``).

The embedding of a word is context-free and cached; the encoder runs per text. ``load`` returns
None when the installed package is anything but this architecture (another spaCy major version,
static vectors, other attributes): the caller then loads spaCy. Tests compare the vectors with
spaCy's on real texts and on unusual words.
"""

from __future__ import annotations

import configparser
import importlib.util
import json
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from mmintent.core.msgpack import unpack

SYMBOLS_FILE = Path(__file__).resolve().parent.parent / "resources" / "spacy_symbols.json"
ATTRIBUTES = ("NORM", "PREFIX", "SUFFIX", "SHAPE", "SPACY", "IS_SPACE")
SUPPORTED_SPACY = "3.8."  # the spaCy whose string ids and lexeme attributes this reproduces
_MASK64 = (1 << 64) - 1
WORD_CACHE = 10_000  # embedded words kept
LAYERNORM_EPS = 1e-8  # thinc's LayerNorm adds this to the variance


def murmurhash64a(data: bytes, seed: int) -> int:
    """MurmurHash64A (murmurhash's ``hash64``, spaCy's string hash with seed 1)."""
    m, r = 0xC6A4A7935BD1E995, 47
    h = (seed ^ (len(data) * m)) & _MASK64
    blocks = len(data) // 8
    for i in range(blocks):
        k = int.from_bytes(data[8 * i:8 * i + 8], "little")
        k = (k * m) & _MASK64
        k ^= k >> r
        k = (k * m) & _MASK64
        h ^= k
        h = (h * m) & _MASK64
    tail = data[8 * blocks:]
    if tail:
        for i in reversed(range(len(tail))):
            h ^= tail[i] << (8 * i)
        h = (h * m) & _MASK64
    h ^= h >> r
    h = (h * m) & _MASK64
    return h ^ (h >> r)


def _fmix64(k: int) -> int:
    k ^= k >> 33
    k = (k * 0xFF51AFD7ED558CCD) & _MASK64
    k ^= k >> 33
    k = (k * 0xC4CEB9FE1A85EC53) & _MASK64
    return k ^ (k >> 33)


def thinc_hash(value: int, seed: int) -> tuple[int, int, int, int]:
    """thinc's ``NumpyOps.hash`` of one 64-bit id: four 32-bit keys."""
    h1 = (value * 0x87C37B91114253D5) & _MASK64
    h1 = ((h1 << 31) | (h1 >> 33)) & _MASK64
    h1 = (h1 * 0x4CF5AD432745937F) & _MASK64
    h1 ^= seed ^ 8
    h2 = seed ^ 8
    h1 = (h1 + h2) & _MASK64
    h2 = (h2 + h1) & _MASK64
    h1, h2 = _fmix64(h1), _fmix64(h2)
    h1 = (h1 + h2) & _MASK64
    h2 = (h2 + h1) & _MASK64
    return h1 & 0xFFFFFFFF, h1 >> 32, h2 & 0xFFFFFFFF, h2 >> 32


def word_shape(text: str) -> str:
    """spaCy's ``word_shape``: "Book" -> "Xxxx", "2nd" -> "dxx"."""
    if len(text) >= 100:
        return "LONG"
    shape, last, seq = [], "", 0
    for char in text:
        if char.isalpha():
            shape_char = "X" if char.isupper() else "x"
        elif char.isdigit():
            shape_char = "d"
        else:
            shape_char = char
        if shape_char == last:
            seq += 1
        else:
            seq, last = 0, shape_char
        if seq < 4:
            shape.append(shape_char)
    return "".join(shape)


class NumpyTok2Vec:
    """``vectors(tokens)`` -> (T, width) float32, as the package's tok2vec gives them."""

    def __init__(self, tables: list[tuple[np.ndarray, int]], embed: dict[str, np.ndarray],
                 layers: list[dict[str, np.ndarray]], pad: int, norms: dict[int, str],
                 symbols: dict[str, int]) -> None:
        self.tables = tables  # per attribute: (rows, width) table and its seed
        self.embed = embed  # W (width, pieces, 6 * width), b, G, beta of the mixing layer
        self.layers = layers  # per encoder layer: W (width, pieces, 3 * width), b, G, beta
        self.pad = pad  # zero rows around each text
        self.norms = norms  # lexeme_norm: string id -> norm
        self.symbols = symbols
        self.width = int(embed["G"].shape[0])
        self._embed = _maxout(embed)
        self._layers = [_maxout(layer) for layer in layers]
        self._cache: OrderedDict[str, np.ndarray] = OrderedDict()
        # the window layers as a compiled graph (``mmintent.models.compiled``), set by the
        # answer path where ONNX Runtime is installed; None: ``_maxout_norm`` in NumPy
        self.compiled: Any = None

    # -- per word --------------------------------------------------------------------------
    def string_id(self, text: str) -> int:
        """spaCy's id of a string (StringStore.add)."""
        if not text:
            return 0
        symbol = self.symbols.get(text)
        if symbol is not None:
            return symbol
        return murmurhash64a(text.encode("utf8"), 1)

    def attribute_ids(self, word: str) -> list[int]:
        """The uint64 values of ATTRIBUTES for ``word`` (a token with a trailing space)."""
        key = self.string_id(word)
        norm = self.norms.get(key, word.lower()) if word else ""
        return [self.string_id(norm), self.string_id(word[:1]), self.string_id(word[-3:]),
                self.string_id(word_shape(word)), 1, int(word.isspace())]

    def word_vector(self, word: str) -> np.ndarray:
        """The context-free embedding of ``word`` (width,), cached."""
        cached = self._cache.get(word)
        if cached is not None:
            self._cache.move_to_end(word)
            return cached
        parts = []
        for (table, seed), value in zip(self.tables, self.attribute_ids(word)):
            keys = [key % table.shape[0] for key in thinc_hash(value, seed)]
            parts.append(table[keys].sum(axis=0, dtype=np.float32))
        vector = _maxout_norm(np.concatenate(parts)[None, :], self._embed)[0]
        self._cache[word] = vector
        if len(self._cache) > WORD_CACHE:
            self._cache.popitem(last=False)
        return vector

    # -- per text --------------------------------------------------------------------------
    def vectors(self, words: list[str]) -> np.ndarray:
        """(T, width) float32: the tok2vec output of a doc of ``words``. Every padding row is
        computed, as thinc does, though the last layers' outer ones are never read: fewer
        rows would make BLAS round some short texts differently."""
        if not words:
            return np.zeros((0, self.width), dtype=np.float32)
        pad = np.zeros((self.pad, self.width), dtype=np.float32)
        x = np.concatenate([pad, np.stack([self.word_vector(w) for w in words]), pad])
        if self.compiled is not None:
            return self.compiled.run(words=x)[0][self.pad:len(x) - self.pad]
        for layer in self._layers:
            window = np.zeros((len(x), 3, self.width), dtype=np.float32)
            window[1:, 0] = x[:-1]
            window[:, 1] = x
            window[:-1, 2] = x[1:]
            x = x + _maxout_norm(window.reshape(len(x), -1), layer)
        return np.ascontiguousarray(x[self.pad:len(x) - self.pad])


def _maxout(layer: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    """A Maxout + LayerNorm layer as ``_maxout_norm`` runs it: the weight (nI, nO * pieces) (a
    transposed view: a contiguous copy is faster to multiply by, but rounds differently), the
    bias (nO * pieces,), G and beta (nO,)."""
    weight = layer["W"]
    n_out, pieces, n_in = weight.shape
    return (weight.reshape(n_out * pieces, n_in).T,
            layer["b"].reshape(n_out * pieces), layer["G"], layer["beta"])


def _maxout_norm(x: np.ndarray, layer: tuple[np.ndarray, ...]) -> np.ndarray:
    """thinc's Maxout (pieces) then LayerNorm, on rows x (N, nI) -> (N, nO), of a layer as
    ``_maxout`` gives it. The pieces' max is taken with ``np.maximum`` over the strided pieces
    (a reduction over a last axis of 3 is twenty times slower); the LayerNorm's mean and
    variance are ``np.mean`` and ``np.var``'s own sums and divisions."""
    weight, bias, gain, shift = layer
    n_out = len(gain)
    pieces = len(bias) // n_out
    y = x @ weight + bias
    best = y if pieces == 1 else np.maximum(y[:, 0::pieces], y[:, 1::pieces])
    for piece in range(2, pieces):
        np.maximum(best, y[:, piece::pieces], out=best)
    count = np.float32(n_out)
    centred = best - np.add.reduce(best, axis=1, keepdims=True) / count
    var = np.add.reduce(centred * centred, axis=1, keepdims=True) / count
    var += np.float32(LAYERNORM_EPS)
    return (centred * var ** np.float32(-0.5)) * gain + shift


def package_dir(package: str) -> Path | None:
    """The data folder of an installed spaCy pipeline package, found without importing it."""
    folder = package_dir_of(package)
    if folder is None:
        return None
    found = sorted(folder.glob("*/config.cfg"))
    return found[0].parent if len(found) == 1 else None


def load(package: str) -> NumpyTok2Vec | None:
    """The NumPy tok2vec of an installed spaCy package, or None where it would not be
    exactly spaCy's (the caller loads spaCy then)."""
    if not (spacy_version() or "").startswith(SUPPORTED_SPACY):
        return None
    folder = package_dir(package)
    if folder is None or not _supported_config(folder / "config.cfg"):
        return None
    try:
        return _read(folder)
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError):
        return None


def spacy_version() -> str | None:
    """The installed spaCy's version, from its ``about.py`` (importing spaCy takes a second;
    ``importlib.metadata`` a fifth of one)."""
    import re

    folder = package_dir_of("spacy")
    if folder is None:
        return None
    try:
        found = re.search(r'^__version__ = "([^"]+)"', (folder / "about.py").read_text("utf-8"),
                          re.MULTILINE)
    except OSError:
        return None
    return found.group(1) if found else None


def package_dir_of(name: str) -> Path | None:
    """The folder of an installed Python package, found without importing it."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def _supported_config(path: Path) -> bool:
    """Whether the package's tok2vec is the architecture this module reproduces."""
    parser = configparser.ConfigParser(interpolation=None)
    try:
        parser.read(path, encoding="utf-8")
        model = parser["components.tok2vec.model"]
        embed = parser["components.tok2vec.model.embed"]
        encode = parser["components.tok2vec.model.encode"]
        return (parser["components.tok2vec"].get("factory") == '"tok2vec"'
                and model.get("@architectures") == '"spacy.Tok2Vec.v2"'
                and embed.get("@architectures") == '"spacy.MultiHashEmbed.v2"'
                and json.loads(embed["attrs"]) == list(ATTRIBUTES)
                and embed.get("include_static_vectors") == "false"
                and encode.get("@architectures") == '"spacy.MaxoutWindowEncoder.v2"'
                and encode.get("window_size") == "1")
    except (KeyError, ValueError, configparser.Error):
        return False


def _read(folder: Path) -> NumpyTok2Vec | None:
    data = unpack((folder / "tok2vec" / "model").read_bytes())
    nodes, params = data["nodes"], data["params"]
    attrs = [{k: unpack(v) for k, v in a.items()} for a in data["attrs"]]
    names = [node["name"] for node in nodes]
    hash_nodes = [i for i, name in enumerate(names) if name == "hashembed"]
    maxouts = [i for i, name in enumerate(names) if name == "maxout"]
    norms = [i for i, name in enumerate(names) if name == "layernorm"]
    encoders = [i for i, name in enumerate(names)
                if name == "residual(expand_window>>maxout>>layernorm>>dropout)"]
    extract = [a.get("columns") for n, a in zip(names, attrs) if n == "extract_features"]
    pads = [a["pad"] for n, a in zip(names, attrs) if n.startswith("with_array(residual(")]
    if extract != [list(ATTRIBUTES)] or len(hash_nodes) != len(ATTRIBUTES) or len(pads) != 1 \
            or len(maxouts) != len(encoders) + 1 or len(norms) != len(maxouts):
        return None
    columns = [attrs[i]["column"] for i in hash_nodes]
    if columns != list(range(len(ATTRIBUTES))):
        return None
    tables = [(np.ascontiguousarray(params[i]["E"], dtype=np.float32), int(attrs[i]["seed"]))
              for i in hash_nodes]
    layers = [{"W": np.asarray(params[m]["W"], dtype=np.float32),
               "b": np.asarray(params[m]["b"], dtype=np.float32),
               "G": np.asarray(params[n]["G"], dtype=np.float32),
               "beta": np.asarray(params[n]["b"], dtype=np.float32)}
              for m, n in zip(maxouts, norms)]
    width = tables[0][0].shape[1]
    embed, encoder = layers[0], layers[1:]
    if embed["W"].shape[2] != width * len(ATTRIBUTES) or any(
            layer["W"].shape != (width, layer["W"].shape[1], 3 * width) for layer in encoder):
        return None
    lookups = folder / "vocab" / "lookups.bin"
    table: dict[int, str] = {}
    if lookups.is_file():
        table = dict(unpack(lookups.read_bytes()).get("lexeme_norm", {}))
    symbols = json.loads(SYMBOLS_FILE.read_text(encoding="utf-8"))["ids"]
    return NumpyTok2Vec(tables, embed, encoder, int(pads[0]), table, symbols)

