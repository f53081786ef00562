"""A CSV row of the logger as text: the cells, and the short way for rows shaped like the first.

:func:`shaped_row` writes a row whose payload has the keys, value types and list lengths of the
row its :class:`Shape` was taken from, and whose text cells need no quoting or escaping, with one
``str.join`` instead of flattening it and calling the csv writer; for any other row it returns
None and :class:`~mavguide.telemetry.record.files.CsvAppender` takes the general path.  Both give the
same bytes (``tests/test_telemetry_decode.py``).
"""
from __future__ import annotations

import json

__all__ = ["NUMBERS", "Shape", "cell", "shaped_row"]

NUMBERS = (float, int)


def cell(value) -> str:
    """The text of a cell that is not a number."""
    kind = type(value)
    if kind is float:
        return repr(value)
    if kind is str:
        # One record per line, always: escape line breaks.
        if "\n" in value or "\r" in value:
            return value.replace("\r", "\\r").replace("\n", "\\n")
        return value
    if value is None:
        return ""
    if kind is bool:
        return "true" if value else "false"
    return json.dumps(value) if kind in (list, dict) else str(value)


class Shape:
    """What :func:`shaped_row` compares a payload with: keys, value types, list lengths
    (-1: a scalar), the types of the row's payload cells and which of them are not numbers."""

    __slots__ = ("keys", "kinds", "lengths", "cells", "texts")

    def __init__(self, keys: list[str], kinds: tuple, lengths: list[int], cells: tuple):
        self.keys, self.kinds, self.lengths, self.cells = keys, kinds, lengths, cells
        self.texts = [k for k, kind in enumerate(cells) if kind not in NUMBERS]

    @classmethod
    def of(cls, payload: dict) -> Shape | None:
        """The shape of a non-empty payload of scalars and flat non-empty lists; None for any other."""
        if not payload:
            return None  # flattened to one "value" cell
        lengths = []
        cells: list[type] = []
        for value in payload.values():
            if type(value) is dict:
                return None
            if type(value) is list:
                if not value or any(type(x) in (list, dict) for x in value):
                    return None
                lengths.append(len(value))
                cells += map(type, value)
            else:
                lengths.append(-1)
                cells.append(type(value))
        return cls(list(payload), tuple(map(type, payload.values())), lengths, tuple(cells))


def _plain(text: str) -> bool:
    """True if the csv writer writes ``text`` as it is (no quoting) and ``cell`` too (no escaping)."""
    return "," not in text and '"' not in text and "\n" not in text and "\r" not in text


def shaped_row(shape: Shape, times: str, payload: dict, identity: tuple | None) -> str | None:
    """The row's line: ``times`` (``"<rx>,<ts>,"``), the payload's cells, ``identity`` (``(zid, eid)``,
    None for a file without those columns) and an empty ``extra``; None when the payload is not
    shaped like ``shape`` or a cell needs quoting or escaping."""
    values = list(payload.values())
    if tuple(map(type, values)) != shape.kinds or list(payload) != shape.keys:
        return None
    cells: list = []
    for value, n in zip(values, shape.lengths, strict=True):
        if n < 0:
            cells.append(value)
        elif len(value) == n:
            cells += value
        else:
            return None
    if tuple(map(type, cells)) != shape.cells:  # a nested list, or an element of another type
        return None
    for k in shape.texts:
        text = cells[k]
        if type(text) is not str:
            text = cells[k] = cell(text)
        if not _plain(text):
            return None
    if identity is not None:
        zid, eid = identity
        if zid is not None and not _plain(zid):
            return None
        cells += ("" if zid is None else zid, "" if eid is None else eid)
    cells.append("")  # nothing extra
    # str of a float is its repr, as the csv writer writes it.
    return times + ",".join(map(str, cells)) + "\n"
