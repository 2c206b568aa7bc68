"""The weights file of a model folder, ``model.safetensors``, in its two layouts.

DIET's randomly connected layers keep about a fifth of their weights behind fixed 0/1 masks.
Stored dense (layout "dense", model-folder formats 1 and 2), each masked table takes its full size
twice, once for the weights and once for the float mask, though four fifths of the weights
never act: 14 MB for a DIET-M on the full dataset, most of it zeros. Layout "compact" (format 3)
stores, for every masked weight, only the entries its mask keeps (float32, in row-major order)
and the mask as bits (uint8, ``numpy.packbits`` order, the last byte padded with zero bits):
about 0.93 bytes per table entry instead of 8, 1.9 MB for the same DIET-M. Unmasked tensors
are stored as they are in both layouts.

Loading a compact file forms the dense tensors again, zeros where a mask is 0. The masked
layers compute ``weight * mask``, so the model's outputs are the same numbers as from the
dense file, whatever that held where the masks are 0 (a test compares the predictions).

A module names its masked weight with a class attribute ``MASKED_WEIGHT`` (the state-dict key
of the weight relative to the module; its mask is the module's ``mask`` buffer).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mmintent.core.errors import ModelError

if TYPE_CHECKING:
    import torch

DENSE, COMPACT = "dense", "compact"
METADATA_KEY = "mmintent"  # the weights file's one metadata entry (format 3)
LAYOUTS = (DENSE, COMPACT)


def masked_weights(model: torch.nn.Module) -> dict[str, str]:
    """State-dict keys of every masked weight of ``model`` -> the key of its mask."""
    pairs: dict[str, str] = {}
    for name, module in model.named_modules():
        weight = getattr(type(module), "MASKED_WEIGHT", None)
        if weight is not None:
            prefix = f"{name}." if name else ""
            pairs[prefix + weight] = prefix + "mask"
    return pairs


def compact_tensors(state: Mapping[str, torch.Tensor], masked: Mapping[str, str]
                    ) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """A dense state dict -> (tensors, metadata) of the compact layout.

    The metadata is one entry, METADATA_KEY, a JSON object: the "layout" and, under "masked",
    each masked weight's [mask key, rows, cols] (one entry because safetensors writes several
    in a random order, and the same model must give the same bytes). A mask must hold only 0
    and 1.
    """
    import torch

    tensors = {key: value.detach().contiguous() for key, value in state.items()}
    described: dict[str, list] = {}
    for weight_key, mask_key in masked.items():
        weight, mask = tensors[weight_key], tensors[mask_key]
        if weight.shape != mask.shape or weight.dim() != 2:
            raise ValueError(f"{weight_key}: weight {tuple(weight.shape)} and mask "
                             f"{tuple(mask.shape)} must be tables of the same shape")
        if not ((mask == 0) | (mask == 1)).all():
            raise ValueError(f"{mask_key}: a connection mask holds only 0 and 1")
        keep = mask.flatten() != 0
        tensors[weight_key] = weight.flatten()[keep].contiguous()  # (kept,)
        bits = np.packbits(keep.numpy())  # (ceil(rows * cols / 8),) uint8
        tensors[mask_key] = torch.from_numpy(bits)
        described[weight_key] = [mask_key, *weight.shape]
    description = {"layout": COMPACT, "masked": described}
    return tensors, {METADATA_KEY: json.dumps(description, sort_keys=True)}


def dense_tensors(tensors: Mapping[str, np.ndarray], metadata: Mapping[str, str] | None,
                  path: Path) -> tuple[dict[str, np.ndarray], str]:
    """The tensors of a weights file in either layout (NumPy arrays, as
    ``safetensors.numpy`` reads them) -> (dense state dict, layout).

    A file without METADATA_KEY is dense (formats 1 and 2 wrote none). Anything inconsistent raises
    ModelError naming ``path`` and the tensor.
    """
    if METADATA_KEY not in (metadata or {}):
        return dict(tensors), DENSE
    try:
        description = json.loads(metadata[METADATA_KEY])
        layout = description["layout"]
    except (ValueError, TypeError, KeyError):
        raise ModelError(f"{path}: its {METADATA_KEY!r} metadata is not a JSON object with "
                         "a 'layout'") from None
    if layout not in LAYOUTS:
        raise ModelError(f"{path}: unknown weights layout {layout!r} (expected one of "
                         f"{', '.join(LAYOUTS)})")
    result = dict(tensors)
    if layout == DENSE:
        return result, layout
    try:
        pairs = {str(w): (str(m), int(r), int(c))
                 for w, (m, r, c) in description["masked"].items()}
    except (ValueError, TypeError, KeyError, AttributeError):
        raise ModelError(f"{path}: the compact layout's 'masked' metadata is not a JSON "
                         "object of [mask, rows, cols]") from None
    for weight_key, (mask_key, rows, cols) in pairs.items():
        values, bits = tensors.get(weight_key), tensors.get(mask_key)
        if values is None or bits is None:
            raise ModelError(f"{path}: masked weight {weight_key!r} or its mask {mask_key!r} "
                             "is missing")
        size = rows * cols
        if rows < 0 or cols < 0 or bits.dtype != np.uint8 \
                or tuple(bits.shape) != ((size + 7) // 8,):
            raise ModelError(f"{path}: mask {mask_key!r} has shape {tuple(bits.shape)} "
                             f"{_dtype(bits)}, expected ({(size + 7) // 8},) uint8 bits of a "
                             f"{rows} x {cols} table")
        packed = bits
        padding = 8 * len(packed) - size
        if padding and packed[-1] & ((1 << padding) - 1):
            raise ModelError(f"{path}: mask {mask_key!r} has bits set past its {size} entries")
        keep = np.unpackbits(packed, count=size).view(bool)  # (rows * cols,)
        kept = int(keep.sum())
        if values.ndim != 1 or values.shape[0] != kept or values.dtype != np.float32:
            raise ModelError(f"{path}: masked weight {weight_key!r} has shape "
                             f"{tuple(values.shape)} {_dtype(values)}, its mask keeps {kept} "
                             "float32 entries")
        weight = np.zeros(size, dtype=np.float32)
        weight[keep] = values
        result[weight_key] = weight.reshape(rows, cols)
        result[mask_key] = keep.reshape(rows, cols).astype(np.float32)
    return result, layout


def _dtype(array: np.ndarray) -> str:
    """A dtype as the messages name it (torch's spelling, as before: torch.float32)."""
    return f"torch.{array.dtype.name}"
