"""Where a key of a TOML configuration stands: :class:`Locator` turns a key path
(``arm[1].model``) into ``file:line: arm[1].model`` for an error message, :func:`check_keys`
refuses a key a table does not have, naming it there (the cell's and the scenario's TOML)."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from coreach.exceptions import ConfigurationError

__all__: list[str] = []  # package-internal: coreach.robots.cell_config and coreach.sim.config


def check_keys(
    table: Mapping[str, Any], allowed: set[str], where: str, locate: Locator
) -> None:
    for key in table:
        if key not in allowed:
            raise ConfigurationError(
                locate(f"{where}.{key}"), table[key], f"one of the keys {sorted(allowed)}"
            )


class Locator:
    """Turn a key path such as ``arm[1].model`` into ``file:line: arm[1].model``.

    tomllib reports no positions for valid documents, so the line is found by scanning the text
    for the section header and then the ``key =`` line inside it.
    """

    _HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.]+)\s*\]\]?")
    _KEY = re.compile(r"^\s*([A-Za-z0-9_]+)\s*=")

    def __init__(self, text: str | None, source: str) -> None:
        self._lines = text.splitlines() if text is not None else []
        self._source = source

    def __call__(self, key_path: str) -> str:
        line = self._find(key_path)
        prefix = f"{self._source}:{line}" if line else self._source
        return f"{prefix}: {key_path}"

    def _find(self, key_path: str) -> int | None:
        if not self._lines:
            return None
        m = re.match(r"^([A-Za-z0-9_]+)(?:\[(\d+)\])?(?:\.(.+))?$", key_path)
        if not m:
            return None
        section, index, key = m.group(1), m.group(2), m.group(3)
        occurrence = int(index) if index is not None else 0
        if key is not None and "." in key:
            # "planner.coordination.rate": in a [planner.coordination] table if there is one,
            # else on the "coordination = {...}" line of [planner].
            head, last = key.rsplit(".", 1)
            sub = self._header_line(f"{section}.{head}", 0)
            if sub is not None:
                return self._key_line(sub, last)
            key = key.split(".", 1)[0]
        start = self._header_line(section, occurrence)
        if start is None:
            # A top-level key (no section).
            for i, line in enumerate(self._lines):
                if self._HEADER.match(line):
                    break
                k = self._KEY.match(line)
                if k and k.group(1) == section:
                    return i + 1
            return None
        return start + 1 if key is None else self._key_line(start, key)

    def _header_line(self, section: str, occurrence: int) -> int | None:
        """0-based line of the ``occurrence``-th ``[section]`` / ``[[section]]`` header."""
        seen = -1
        for i, line in enumerate(self._lines):
            h = self._HEADER.match(line)
            if h and h.group(2) == section:
                seen += 1
                if seen == occurrence:
                    return i
        return None

    def _key_line(self, start: int, key: str) -> int:
        """1-based line of ``key =`` in the table whose header is on line ``start`` (0-based)."""
        for i in range(start + 1, len(self._lines)):
            if self._HEADER.match(self._lines[i]):
                break
            k = self._KEY.match(self._lines[i])
            if k and k.group(1) == key:
                return i + 1
        return start + 1
