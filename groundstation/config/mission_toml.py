"""The TOML text of a mission file: read with :mod:`tomllib`, and where each key is.

tomllib gives no positions of keys, so :class:`KeyLines` scans the text for table headers
and ``key =`` lines to find the line of each dotted path; values over several lines (arrays,
multi-line strings) and comments are stepped over. The scan only places faults: the
document itself is always tomllib's.
"""

import re
import tomllib

from groundstation.config.mission_checks import Fault

__all__ = ["KeyLines", "read_toml"]

_KEY_PART = r"""(?:[A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*"|'[^']*')"""
_DOTTED = rf"{_KEY_PART}(?:\s*\.\s*{_KEY_PART})*"
_HEADER = re.compile(rf"\s*(\[\[?)\s*({_DOTTED})\s*\]")
_KEY = re.compile(rf"\s*({_DOTTED})\s*=")
_SYNTAX = re.compile(r"(.*) \(at line (\d+), column (\d+)\)", re.DOTALL)


def _key_path(table: str, dotted: str) -> str:
    """The dotted path of key (or header) text ``dotted`` in table ``table``, unquoted."""
    parts = re.findall(_KEY_PART, dotted)
    names = [part[1:-1] if part[:1] in "\"'" else part for part in parts]
    return ".".join(([table] if table else []) + names)


def _value_end(text: str, depth: int, quote: str | None) -> tuple[int, str | None]:
    """Bracket depth and open multi-line string quote after the value text ``text``, which
    starts with bracket depth ``depth`` inside the multi-line string ``quote`` (or None)."""
    i = 0
    while i < len(text):
        if quote is not None:
            end = text.find(quote, i)
            if end < 0:
                return depth, quote
            i, quote = end + 3, None
        elif text.startswith(('"""', "'''"), i):
            quote, i = text[i : i + 3], i + 3
        elif text[i] in "\"'":
            j = i + 1
            while j < len(text) and text[j] != text[i]:
                j += 2 if text[i] == '"' and text[j] == "\\" else 1
            i = j + 1
        elif text[i] == "#":
            break
        else:
            depth += {"[": 1, "{": 1, "]": -1, "}": -1}.get(text[i], 0)
            depth = max(depth, 0)
            i += 1
    return depth, quote


class KeyLines:
    """Where each table header and key of a TOML text is: its line [1-based] by dotted
    path, and the keys and tables given twice (a value over several lines counts from the
    line of its key). The keys of a table given twice, and of an array of tables, are not
    counted as given twice."""

    def __init__(self, text: str) -> None:
        self.rows = text.split("\n")
        self.lines: dict[str, int] = {}
        """Dotted path -> first line of the key or table, or of the first key under it."""
        self._given: dict[str, int] = {}
        self.duplicates: list[tuple[str, bool, int, int]] = []
        """(path, whether a table, line, first line) of each key or table given again."""
        self.spans: dict[int, int] = {}
        """First line -> last line of each key's value or table (up to the next header)."""
        table, repeated, depth, quote = "", False, 0, None
        header_line = key_line = 0
        for number, row in enumerate(self.rows, 1):
            if depth or quote is not None:
                depth, quote = _value_end(row, depth, quote)
                self.spans[key_line] = number
                continue
            header, key = _HEADER.match(row), _KEY.match(row)
            if header:
                table, is_array = _key_path("", header.group(2)), header.group(1) == "[["
                if header_line:
                    self.spans[header_line] = number - 1
                header_line = number
                repeated = self._note(table, number, True, is_array) or is_array
            elif key:
                key_line = number
                self.spans[number] = number
                self._note(_key_path(table, key.group(1)), number, False, repeated)
                depth, quote = _value_end(row[key.end() :], 0, None)
        if header_line:
            self.spans[header_line] = len(self.rows)

    def _note(self, path: str, number: int, is_table: bool, repeatable: bool) -> bool:
        """Record ``path`` at line ``number``; whether it was given before (and may not)."""
        first = self._given.setdefault(path, number)
        head = path
        while head:
            self.lines.setdefault(head, number)
            head = head.rpartition(".")[0]
        if first == number or repeatable:
            return False
        self.duplicates.append((path, is_table, number, first))
        return True

    def without_duplicates(self) -> str:
        """The text with each key or table given again blanked out, lines kept in place."""
        rows = list(self.rows)
        for _, _, number, _ in self.duplicates:
            for index in range(number - 1, self.spans.get(number, number)):
                rows[index] = ""
        return "\n".join(rows)

    def locate(self, item: Fault) -> Fault:
        """``item`` with the line of its field, else of the nearest enclosing table found."""
        if item.line is not None:
            return item
        path = re.sub(r"\[\d+\]", "", item.path)
        while path and path not in self.lines:
            path = path.rpartition(".")[0]
        return item._replace(line=self.lines.get(path))


def read_toml(text: str, places: KeyLines) -> tuple[dict | None, list[Fault]]:
    """The document of ``text`` (None if unreadable) and its faults as TOML.

    When the text is not TOML and has a key or table given twice, each repetition is a
    fault of its own, and the text is read again without them, so that its other faults
    are found too.
    """
    document, error = _loads(text)
    if error is None or not places.duplicates:
        return document, [error] if error else []
    faults = []
    for path, is_table, number, first in places.duplicates:
        name = f"table [{path}]" if is_table else f"key {path.rpartition('.')[2]}"
        faults.append(Fault(number, path, f"duplicate {name} (first at line {first})"))
    document, error = _loads(places.without_duplicates())
    return document, faults + ([error] if error else [])


def _loads(text: str) -> tuple[dict | None, Fault | None]:
    """``tomllib.loads(text)``, or None and the fault that stopped it, with its line."""
    try:
        return tomllib.loads(text), None
    except tomllib.TOMLDecodeError as exc:
        found = _SYNTAX.fullmatch(str(exc))  # the message ends "(at line L, column C)"
        if found is None:
            return None, Fault(None, "", f"TOML syntax error: {exc}")
        message = f"TOML syntax error: {found.group(1)} (column {found.group(3)})"
        return None, Fault(int(found.group(2)), "", message)
    except (ValueError, RecursionError) as exc:  # e.g. an integer of 5000 digits, deep nesting
        return None, Fault(None, "", f"TOML syntax error: cannot read the text: {exc}")
