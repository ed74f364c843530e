"""Content hashes of arrays and settings, the keys of every cached result."""

from __future__ import annotations

import hashlib
import json

import numpy as np

__all__ = ["content_hash", "describe"]


def content_hash(*arrays, **settings) -> str:
    """A short hash of arrays and settings: the key of every cache entry.

    Parameters
    ----------
    *arrays : array_like
        Arrays hashed by shape and float64 content.
    **settings
        Settings hashed as sorted JSON (``str`` for anything JSON lacks).

    Returns
    -------
    str
        The first 16 hex digits of a SHA-256.

    Examples
    --------
    >>> content_hash([1.0, 2.0], kind="x") == content_hash([1.0, 2.0], kind="x")
    True
    >>> content_hash([1.0, 2.0], kind="x") == content_hash([1.0, 2.5], kind="x")
    False
    """
    digest = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        digest.update(str(a.shape).encode())
        digest.update(a.tobytes())
    digest.update(json.dumps(settings, sort_keys=True, default=str).encode())
    return digest.hexdigest()[:16]


def describe(obj, _depth: int = 0):
    """A JSON-ready description of everything an object holds, for :func:`content_hash`.

    Arrays become their shape and a hash of their bytes, dataclasses and
    plain objects their fields (private ``_`` attributes left out: caches),
    functions their name and compiled code. A class may list attributes that
    do not change what it computes (a training history) in ``describe_skip``.
    Two objects that predict alike
    but were built differently may describe differently; two that describe
    alike hold the same numbers.

    Parameters
    ----------
    obj : object
        A model, a settings dataclass, an array, a number...
    _depth : int
        Nesting level reached (internal; deep structures are refused).

    Returns
    -------
    object
        Nested lists, dicts, strings and numbers.

    Examples
    --------
    >>> describe({"a": 1.0, "b": (2, "x")})
    {'a': '1.0', 'b': [2, 'x']}
    """
    import dataclasses
    import types

    if _depth > 12:
        raise ValueError("obj: nested too deeply to describe")
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, float):
        return repr(obj)
    if isinstance(obj, (np.integer, np.floating)):
        return repr(obj.item())
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {"array": list(a.shape), "dtype": str(a.dtype), "sha": hashlib.sha256(a.tobytes()).hexdigest()[:16]}
    if isinstance(obj, (list, tuple)):
        return [describe(v, _depth + 1) for v in obj]
    if isinstance(obj, dict):
        return {str(k): describe(v, _depth + 1) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, (types.FunctionType, types.MethodType)):
        code = getattr(obj, "__code__", None)
        return {"function": getattr(obj, "__qualname__", repr(obj)),
                "code": hashlib.sha256(code.co_code + repr(code.co_consts).encode()).hexdigest()[:16] if code else ""}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
        return {"type": type(obj).__qualname__, "fields": describe(fields, _depth + 1)}
    if hasattr(obj, "__dict__"):
        skip = set(getattr(type(obj), "describe_skip", ()))
        state = {k: v for k, v in vars(obj).items() if not k.startswith("_") and k not in skip}
        return {"type": f"{type(obj).__module__}.{type(obj).__qualname__}", "state": describe(state, _depth + 1)}
    return {"type": type(obj).__qualname__, "repr": repr(obj)}
