"""glTF JSON documents as pygltflib objects, fast.

pygltflib's ``GLTF2.from_dict`` (dataclasses-json) resolves every field's type hints for every
object it builds: 0.12 s for the GLB of a 4 s clip, which every export reads back to check. The
document's usual shape (plain JSON values in fields pygltflib declares) is built here into the
same dataclasses directly; anything else goes to ``from_dict``.
"""

from __future__ import annotations

import warnings
from typing import Any

import pygltflib as g

_PLAIN = (str, int, float, bool, type(None), list, dict)


def _field_kinds(cls: type) -> dict[str, tuple[str, type | None]]:
    """How :func:`_decode` fills each field of a pygltflib dataclass: ``("plain", None)`` (the JSON
    value as is), ``("one", C)`` (one nested dataclass, or None) or ``("list", C)`` (a list of them).
    Resolved once per class and kept (the type hints are what makes ``from_dict`` slow)."""
    import dataclasses  # noqa: PLC0415
    import typing  # noqa: PLC0415

    cached = _KINDS.get(cls)
    if cached is not None:
        return cached
    hints = typing.get_type_hints(cls)
    kinds: dict[str, tuple[str, type | None]] = {}
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        args = [a for a in typing.get_args(t) if a is not type(None)]
        if typing.get_origin(t) is typing.Union and len(args) == 1:  # Optional[X]
            t = args[0]
        if dataclasses.is_dataclass(t):
            kinds[f.name] = ("one", t)
        elif typing.get_origin(t) is list and typing.get_args(t) and dataclasses.is_dataclass(typing.get_args(t)[0]):
            kinds[f.name] = ("list", typing.get_args(t)[0])
        else:
            kinds[f.name] = ("plain", None)
    _KINDS[cls] = kinds
    return kinds


_KINDS: dict[type, dict[str, tuple[str, type | None]]] = {}


class _Unusual(Exception):
    """A document :func:`_decode` leaves to pygltflib's own (slower, more lenient) decoder."""


def _decode(cls: type, obj: Any) -> Any:
    """A glTF JSON object as the pygltflib dataclass ``cls``, as ``cls.from_dict`` builds it for
    documents of plain JSON types whose every key is a field of the class. Raises :class:`_Unusual`
    for anything else (unknown keys, a nested object that is not an object)."""
    if not isinstance(obj, dict):
        raise _Unusual
    kinds = _field_kinds(cls)
    kw: dict[str, Any] = {}
    for key, value in obj.items():
        kind = kinds.get(key)
        if kind is None:
            raise _Unusual
        if kind[0] == "plain" or value is None:
            if not isinstance(value, _PLAIN):
                raise _Unusual
            kw[key] = value
        elif kind[0] == "one":
            kw[key] = _decode(kind[1], value)
        elif isinstance(value, list):
            kw[key] = [_decode(kind[1], v) for v in value]
        else:
            raise _Unusual
    return cls(**kw)


def document(doc: dict) -> g.GLTF2:
    """The parsed JSON ``doc`` as a :class:`pygltflib.GLTF2`: built field by field for documents of the
    usual shape (3 ms for an exported 4 s clip where ``GLTF2.from_dict`` takes 0.12 s), by
    ``from_dict`` otherwise. Both give equal documents (tests/formats/test_gltf.py)."""
    try:
        return _decode(g.GLTF2, doc)
    except (_Unusual, TypeError):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pygltflib warns on optional fields it types as required
            return g.GLTF2.from_dict(doc)
