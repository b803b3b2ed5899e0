"""Task results stored as data (JSON and ``.npy`` arrays in one ``.npz``), never as pickles.

``vsgym.parallel`` stores each finished task's result for ``--resume``. A pickle would run
whatever code a planted file holds when it is loaded; this format holds data only:
``None``, booleans, numbers (NaN and infinities included), strings, lists, tuples, dicts,
paths, NumPy scalars and arrays (loaded with ``allow_pickle=False``), and dataclasses
defined in vsgym's own modules, rebuilt field by field without calling any code of theirs.
A result with anything else is not stored (its task runs again on resume).
"""

from __future__ import annotations

import dataclasses
import importlib
import io
import json
import os
from pathlib import Path, PurePath
from typing import Any

import numpy as np

__all__ = ["Unstorable", "dump_result", "load_result", "SUFFIX"]

SUFFIX = ".npz"
"""The stored results' file suffix."""
_JSON = "__json__"


class Unstorable(TypeError):
    """A result holding a value this format does not store."""


def _encode(obj: Any, arrays: list[np.ndarray]) -> Any:
    if isinstance(obj, np.generic):  # first: np.float64 is also a float
        if obj.dtype.hasobject:
            raise Unstorable("an object scalar")
        return {"__scalar__": obj.dtype.str, "value": obj.item()}
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise Unstorable("an object array")
        arrays.append(obj)
        return {"__array__": len(arrays) - 1}
    if isinstance(obj, list):
        return [_encode(v, arrays) for v in obj]
    if isinstance(obj, tuple) and not hasattr(obj, "_fields"):
        return {"__tuple__": [_encode(v, arrays) for v in obj]}
    if isinstance(obj, dict):
        return {"__dict__": [[_encode(k, arrays), _encode(v, arrays)] for k, v in obj.items()]}
    if isinstance(obj, PurePath):
        return {"__path__": str(obj)}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        cls = type(obj)
        if not cls.__module__.startswith("vsgym."):
            raise Unstorable(f"a {cls.__module__}.{cls.__qualname__}")
        fields = {f.name: _encode(getattr(obj, f.name), arrays) for f in dataclasses.fields(obj)}
        return {"__dataclass__": f"{cls.__module__}:{cls.__qualname__}", "fields": fields}
    raise Unstorable(f"a {type(obj).__module__}.{type(obj).__qualname__}")


def _dataclass(name: str) -> type:
    module, _, qualname = name.partition(":")
    if not module.startswith("vsgym."):
        raise ValueError(f"not a vsgym dataclass: {name!r}")
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    if not (isinstance(obj, type) and dataclasses.is_dataclass(obj)):
        raise ValueError(f"not a vsgym dataclass: {name!r}")
    return obj


def _decode(doc: Any, arrays: Any) -> Any:
    if isinstance(doc, list):
        return [_decode(v, arrays) for v in doc]
    if not isinstance(doc, dict):
        return doc
    if "__array__" in doc:
        return arrays[f"a{int(doc['__array__'])}"]
    if "__scalar__" in doc:
        return np.dtype(doc["__scalar__"]).type(doc["value"])
    if "__tuple__" in doc:
        return tuple(_decode(v, arrays) for v in doc["__tuple__"])
    if "__dict__" in doc:
        return {_decode(k, arrays): _decode(v, arrays) for k, v in doc["__dict__"]}
    if "__path__" in doc:
        return Path(doc["__path__"])
    if "__dataclass__" in doc:
        cls = _dataclass(doc["__dataclass__"])
        names = {f.name for f in dataclasses.fields(cls)}
        given = doc["fields"]
        if set(given) != names:
            raise ValueError(f"fields of {doc['__dataclass__']} differ: {sorted(given)}")
        obj = object.__new__(cls)  # no __init__ or __post_init__ runs
        for name, value in given.items():
            object.__setattr__(obj, name, _decode(value, arrays))
        return obj
    raise ValueError(f"unknown stored value {sorted(doc)}")


def dump_result(result: Any, path: str | os.PathLike) -> None:
    """Write ``result`` to ``path`` (an ``.npz``).

    Raises:
        Unstorable: the result holds a value of another kind (nothing is written).
    """
    arrays: list[np.ndarray] = []
    text = json.dumps(_encode(result, arrays)).encode()
    entries = {f"a{k}": a for k, a in enumerate(arrays)}
    entries[_JSON] = np.frombuffer(text, dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez(buffer, **entries)
    Path(path).write_bytes(buffer.getvalue())


def load_result(path: str | os.PathLike) -> Any:
    """The result stored at ``path`` (no pickle is loaded, no code of the file runs).

    Raises:
        ValueError, OSError: an unreadable or malformed file.
    """
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    doc = json.loads(arrays.pop(_JSON).tobytes())
    return _decode(doc, arrays)
