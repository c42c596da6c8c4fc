"""The one CSV writer of the tools: ``vkpipe bench`` and ``vkpipe study`` tables."""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Iterable, Sequence

from ..imageio import write_atomically


def format_value(value: object) -> str:
    """A table cell: empty for None, six significant digits for a float, else str()."""
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def write_csv(rows: Iterable[dict], path: str | os.PathLike,
              fields: Sequence[str] | None = None) -> Path:
    """Write ``rows`` to ``path`` (atomically) with a header line.

    The columns are ``fields`` (keys a row lacks are empty cells, keys not in
    ``fields`` are left out), or by default every key of every row in the order
    it first appears."""
    rows = list(rows)
    if fields is None:
        fields = list(dict.fromkeys(key for row in rows for key in row))
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(fields), extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({key: format_value(row.get(key)) for key in fields})
    data = text.getvalue().encode("utf-8")
    return write_atomically(path, lambda handle: handle.write(data))
