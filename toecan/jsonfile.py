"""Reading a JSON file anyone may have edited: bounded in size and nesting, every content problem a ValueError.

State, world and vehicle files are data, whatever they hold. ``json.loads``
alone is not enough for that: it recurses once per nesting level (100 000
``[`` raise ``RecursionError``, which callers expecting ``ValueError`` let
escape), it reads a file of any size into memory, and Python refuses to
convert integers of more than 4300 digits (a plain ``ValueError``, not a
``JSONDecodeError``). ``read_json_file`` checks the size and the nesting
depth before parsing and turns every failure of the content into a
``JsonFileError`` that says what is wrong; only the operating system's
errors (``OSError``: missing, unreadable) stay what they are.
"""

from __future__ import annotations

import json
import os
import re
from typing import Any

from toecan.errors import ToecanError

__all__ = ["JsonFileError", "MAX_BYTES", "MAX_DEPTH", "parse_json", "read_json_file"]

#: Largest file read (bytes): the files read this way are a few kilobytes.
MAX_BYTES = 1 << 20
#: Deepest nesting of arrays and objects accepted (the files read this way nest three or four levels).
MAX_DEPTH = 32

_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_BRACKET = re.compile(r"[\[\]{}]")


class JsonFileError(ToecanError, ValueError):
    """The content is not a JSON document within the bounds (says what is wrong)."""


def _check_depth(text: str, max_depth: int) -> None:
    depth = 0
    for m in _BRACKET.finditer(_STRING.sub('""', text)):
        if m.group() in "[{":
            depth += 1
            if depth > max_depth:
                raise JsonFileError(f"JSON nested too deeply (nested deeper than {max_depth} levels)")
        else:
            depth -= 1


def parse_json(text: str, *, max_depth: int = MAX_DEPTH) -> Any:
    """The document in ``text``; ``JsonFileError`` for anything that is not a JSON document within bounds."""
    _check_depth(text, max_depth)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise JsonFileError(f"not valid JSON ({exc})") from None
    except (ValueError, RecursionError, MemoryError) as exc:  # e.g. an integer of 5000 digits
        raise JsonFileError(f"not usable JSON ({type(exc).__name__}: {exc})") from None


def read_json_file(path: str | os.PathLike[str], *, max_bytes: int = MAX_BYTES, max_depth: int = MAX_DEPTH) -> Any:
    """The JSON document in the file ``path`` (UTF-8); ``JsonFileError`` for its content, ``OSError`` for the file."""
    with open(path, "rb") as f:
        raw = f.read(max_bytes + 1)
    if len(raw) > max_bytes:
        raise JsonFileError(f"larger than {max_bytes // 1024} KiB" if max_bytes % 1024 == 0 else f"larger than {max_bytes} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise JsonFileError(f"not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    return parse_json(text, max_depth=max_depth)
