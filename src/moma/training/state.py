"""Saving training state so that loading it runs no code: ``torch.load(weights_only=True)``.

A learner's state is tensors and plain data (dicts, lists, tuples, numbers, strings, None), plus
numpy arrays (replay buffers, rollouts, numpy generator states). ``weights_only`` unpickling
accepts the former only, so numpy arrays are stored as a tagged dict holding their bytes as a
uint8 tensor, their dtype and shape, and numpy scalars as Python numbers. Anything else (a
dataclass, a class instance) is refused when saving, by name, rather than pickled.
"""

from __future__ import annotations

import io
import os
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from moma.errors import DataError
from moma.io import atomic_write_bytes

_ARRAY = "__moma_ndarray__"


def to_safe(obj: Any, where: str = "state") -> Any:
    """``obj`` with numpy arrays and scalars replaced by what ``weights_only`` loading accepts."""
    if obj is None or isinstance(obj, (bool, int, float, str, bytes, torch.Tensor, torch.dtype, torch.device)):
        return obj
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError(f"{where}: a numpy array of Python objects cannot be saved safely")
        data = np.ascontiguousarray(obj)
        return {_ARRAY: torch.from_numpy(data.reshape(-1).view(np.uint8).copy()), "dtype": data.dtype.str, "shape": list(data.shape)}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (dict, OrderedDict)):
        return type(obj)((k, to_safe(v, f"{where}.{k}")) for k, v in obj.items())
    if isinstance(obj, (list, tuple)):
        items = [to_safe(v, f"{where}[{i}]") for i, v in enumerate(obj)]
        return items if isinstance(obj, list) else tuple(items)
    raise TypeError(f"{where}: {type(obj).__name__} is not plain data; give its state as tensors, numbers and dicts")


def from_safe(obj: Any) -> Any:
    """The inverse of ``to_safe``."""
    if isinstance(obj, dict):
        if _ARRAY in obj:
            raw = obj[_ARRAY].numpy()
            return raw.view(np.dtype(obj["dtype"])).reshape(obj["shape"]).copy()
        return type(obj)((k, from_safe(v)) for k, v in obj.items())
    if isinstance(obj, list):
        return [from_safe(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(from_safe(v) for v in obj)
    return obj


def state_bytes(obj: Any) -> bytes:
    buffer = io.BytesIO()
    torch.save(to_safe(obj), buffer)
    return buffer.getvalue()


def save_state(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` atomically (a crash leaves the previous file or the new one, never half)."""
    path = Path(path)
    atomic_write_bytes(path, state_bytes(obj))
    return path


def load_state_bytes(data: bytes, name: str) -> Any:
    """The state in ``data`` (named ``name`` in errors), what ``torch.load`` would inflate checked
    first against what moma reads from one file (``moma.files.check_zip_bytes``)."""
    from moma.files import check_zip_bytes

    check_zip_bytes(data, name)
    try:
        return from_safe(torch.load(io.BytesIO(data), map_location="cpu", weights_only=True))
    except Exception as err:
        raise DataError(
            f"{name}: not a state file moma can load without running code ({type(err).__name__}: "
            f"{str(err).splitlines()[0] if str(err) else ''}); moma never unpickles checkpoints"
        ) from None


def load_state(path: str | os.PathLike) -> Any:
    """Read a file written by ``save_state`` (``weights_only``: no code runs, whatever the file holds)."""
    from moma.files import read_all

    return load_state_bytes(read_all(path, "state file", "a file written by moma.training.state.save_state"), str(path))
