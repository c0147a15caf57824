"""The one strict reader of tetherjax's TOML input files (sweep files, risk files).

Reading: at most :data:`MAX_FILE_BYTES` bytes are read (``/dev/zero`` or a huge file is
refused before it fills the memory), the text must be UTF-8 and TOML, and values nested
too deeply for the parser are refused.  Checking: :class:`Checker` turns every wrong
value into one line ``FILE: KEY: problem`` of the caller's error class, naming the
file, the key, the value found and what is allowed (an unknown key gets the nearest
allowed one as a suggestion).  Each kind of file keeps its own error class
(:class:`tetherjax.SweepFileError`, :class:`tetherjax.RiskFileError`).
"""

from __future__ import annotations

import datetime
import difflib
import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

MAX_FILE_BYTES = 1 << 20
"""Largest input file read (1 MiB): the largest shipped file is a few kB, and a file
of explicit axis values or samples this size already holds some 50,000 numbers."""


def read_toml(path: str | Path, error: type[Exception], what: str) -> tuple[str, dict[str, Any]]:
    """The text of the TOML file ``path`` and its parsed contents; every way of not
    being one (missing, a folder, too large, not UTF-8, not TOML, nested too deeply)
    raises ``error`` with one line naming the file.  ``what`` names the kind of file
    in messages (e.g. ``"sweep files"``)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a file") from None
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise error(
            f"{path}: larger than {MAX_FILE_BYTES:,} bytes (1 MiB), the most read: "
            f"{what} are short TOML texts (is it the right file?)"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(
            f"{path}: not a UTF-8 text file (byte {exc.start}: {raw[exc.start:exc.start + 1]!r}); "
            f"{what} are TOML, which is UTF-8"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise error(
            f"{path}: values nested too deeply to read (arrays or inline tables inside "
            f"each other hundreds of levels deep); none of the {what} needs that"
        ) from None
    return text, data


def kind(value: Any) -> str:
    """A value as messages show it: its TOML type and, for scalars, the value."""
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, str):
        return f"a string ({value!r})"
    return f"{type(value).__name__} {value!r}"


def suggestion(word: str, choices: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the nearest of ``choices`` (``-``/``_`` and case
    ignored), or ``""`` when none is near."""
    choices = list(choices)
    norm = {c.lower().replace("-", "_"): c for c in choices}
    close = difflib.get_close_matches(word.lower().replace("-", "_"), list(norm), n=1, cutoff=0.6)
    return f" (did you mean {norm[close[0]]!r}?)" if close else ""


class Checker:
    """The checks of one file's values; each failure is ``error("FILE: KEY: problem")``."""

    def __init__(self, path: str | Path, error: type[Exception]) -> None:
        self.path = Path(path)
        self.error_type = error

    def error(self, key: str, message: str) -> Exception:
        return self.error_type(f"{self.path}: {key}: {message}")

    def table(self, value: Any, key: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table ([{key}]), got {kind(value)}")
        return value

    def keys(self, table: Mapping[str, Any], key: str, allowed: tuple[str, ...]) -> None:
        for k in table:
            if k not in allowed:
                where = f"{key}.{k}" if key else k
                raise self.error(where, f"unknown key{suggestion(k, allowed)}; allowed keys "
                                        f"are {', '.join(allowed)}")

    def number(self, value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number, got {kind(value)}")
        if isinstance(value, int):
            try:
                return float(value)
            except OverflowError:  # an integer beyond float64
                raise self.error(key, f"{value} is beyond the range of float64 numbers") from None
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value!r}")
        return float(value)

    def integer(self, value: Any, key: str, minimum: int | None = None,
                maximum: int | None = None, *, whole_floats: bool = False) -> int:
        """An integer in [minimum, maximum]; ``whole_floats``: 1e6 is read as 1000000
        (2.5 never becomes 2)."""
        if whole_floats and isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {kind(value)}")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be an integer >= {minimum:,}, got {value:,}")
        if maximum is not None and value > maximum:
            raise self.error(key, f"must be an integer <= {maximum:,}, got {value:,}")
        return value

    def string(self, value: Any, key: str, allowed: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            hint = f"one of {', '.join(repr(a) for a in allowed)}" if allowed else "a string"
            raise self.error(key, f"must be {hint}, got {kind(value)}")
        if allowed is not None and value not in allowed:
            choices = ", ".join(repr(a) for a in allowed)
            raise self.error(key, f"must be one of {choices}, got {value!r}")
        return value

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {kind(value)}")
        return value

    def date(self, value: Any, key: str) -> str:
        """A TOML date-time (an offset one converted to UTC) or a string, as ISO 8601."""
        if isinstance(value, datetime.datetime):
            if value.tzinfo is not None:
                value = value.astimezone(datetime.timezone.utc).replace(tzinfo=None)
            return value.isoformat()
        if isinstance(value, datetime.date):
            return value.isoformat()
        if not isinstance(value, str):
            raise self.error(key, f"must be a date-time (e.g. 2000-03-20T12:00:00), got {kind(value)}")
        return value

    def matrix(self, value: Any, key: str) -> list[list[float]]:
        """A square array of arrays of finite numbers."""
        if not isinstance(value, list) or not all(isinstance(row, list) for row in value):
            raise self.error(key, f"must be an array of arrays of numbers (a matrix), got "
                                  f"{kind(value)}")
        rows = [[self.number(v, f"{key}[{i}][{j}]") for j, v in enumerate(row)]
                for i, row in enumerate(value)]
        if any(len(row) != len(rows) for row in rows):
            raise self.error(key, f"must be square, got rows of lengths "
                                  f"{', '.join(str(len(r)) for r in rows)}")
        return rows
