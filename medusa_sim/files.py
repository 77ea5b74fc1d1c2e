"""Reading the files a user gives (CSV tables, TOML and JSON documents): one place for what can go wrong
with them, each failure a ConfigError that names the file (and the row and column)."""

from __future__ import annotations

import csv
import json
import math
import os
import stat
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from medusa_sim.errors import ConfigError

#: The largest TOML or JSON document read [bytes]: a scenario, vehicle or campaign file is a few
#: kB; this bounds what a wrong path costs (a device such as /dev/zero is refused as not a file).
MAX_DOCUMENT_BYTES = 64 * 2**20
#: The largest CSV table read [bytes] (a command file or a log; read whole into lists of cells,
#: some ten times its size in memory).
MAX_CSV_BYTES = 512 * 2**20


def read_csv(path: str | os.PathLike, what: str) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """A CSV file's header and its non-blank rows.

    Args:
        path: the file (UTF-8; a spreadsheet's byte-order mark is accepted).
        what: what the file is, for messages ("commands", "the log").

    Returns:
        (the header's cells, stripped; (row number as a spreadsheet counts it, the header being
        row 1, cells) for each row that is not blank).

    Raises:
        ConfigError: unreadable, not UTF-8, not CSV, or empty.
    """
    path = Path(path)
    with _reading(path, what):
        _check_file(path, what, MAX_CSV_BYTES)
        try:
            with path.open(newline="", encoding="utf-8-sig") as fh:
                rows = list(csv.reader(fh))
        except csv.Error as exc:
            raise ConfigError(f"{path}: not a CSV file ({exc})") from None
    if not rows:
        raise ConfigError(f"{path}: empty file, expected a header row")
    body = [(i + 2, r) for i, r in enumerate(rows[1:]) if any(cell.strip() for cell in r)]
    return [h.strip() for h in rows[0]], body


def number_cell(path: str | os.PathLike, row_no: int, name: str, text: str) -> float:
    """One CSV cell as a finite number.

    Raises:
        ConfigError: not a number or not finite, naming the file, row and column.
    """
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{path}: row {row_no}, column {name}: not a number ({text!r})") from None
    if not math.isfinite(value):
        raise ConfigError(f"{path}: row {row_no}, column {name} = {text}: not finite")
    return value


def read_toml(path: str | os.PathLike, what: str) -> dict:
    """A TOML document.

    Args:
        path: the file.
        what: what the file is, for messages ("the scenario file", "the vehicle file").

    Raises:
        ConfigError: unreadable, not UTF-8, not TOML, or nested too deeply.
    """
    return _read_document(path, what, "TOML", tomllib.loads, tomllib.TOMLDecodeError)


def read_json(path: str | os.PathLike, what: str):
    """A JSON document.

    Args:
        path: the file.
        what: what the file is, for messages.

    Raises:
        ConfigError: unreadable, not UTF-8, not JSON, or nested too deeply.
    """
    return _read_document(path, what, "JSON", json.loads, json.JSONDecodeError)


def _read_document(path: str | os.PathLike, what: str, kind: str, loads, decode_error: type[Exception]):
    """``loads`` of the file's text, every failure a ConfigError naming the file (``kind``: the
    format's name, for messages; ``decode_error``: the exception ``loads`` raises on bad text)."""
    path = Path(path)
    with _reading(path, what):
        _check_file(path, what, MAX_DOCUMENT_BYTES)
        with path.open("rb") as fh:
            data = fh.read(MAX_DOCUMENT_BYTES + 1)  # a file that grew since it was looked at
        if len(data) > MAX_DOCUMENT_BYTES:
            raise ConfigError(f"{path}: larger than {MAX_DOCUMENT_BYTES} bytes, too large for {what}")
        text = data.decode("utf-8")
    try:
        return loads(text)
    except decode_error as exc:
        raise ConfigError(f"{path}: not valid {kind}, expected {what} ({exc})") from None
    except RecursionError:
        raise ConfigError(f"{path}: nested too deeply to be {what}") from None


def _check_file(path: Path, what: str, limit: int) -> None:
    """Only a regular file of at most ``limit`` bytes is read: a device (/dev/zero), a pipe or a
    folder given by mistake would be read for ever or fail obscurely, a huge file fill the memory.

    Raises:
        ConfigError: naming the file and what it is. OSError: it cannot be looked at.
    """
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "a device, pipe or socket"
        raise ConfigError(f"{path}: {kind}, not a file; expected {what}")
    if st.st_size > limit:
        raise ConfigError(f"{path}: {st.st_size} bytes, more than the {limit} bytes read for {what}")


@contextmanager
def _reading(path: Path, what: str) -> Iterator[None]:
    """A file that cannot be read, or is not UTF-8, as a ConfigError naming it."""
    try:
        yield
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text ({exc.reason})") from None
