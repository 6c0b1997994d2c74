"""Small table writers for the sweep summaries (CSV written atomically, Markdown lines)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from autolycus_mj.atomic import atomic_write_text

__all__ = ["fmt", "write_csv", "write_markdown"]


def fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.{digits}g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(fmt(x, digits) for x in v) + "]"
    return str(v)


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> None:
    """Rows as CSV (full precision; missing values empty)."""
    cols = list(columns) if columns is not None else list(dict.fromkeys(k for r in rows for k in r))
    extra = [k for k in dict.fromkeys(k for r in rows for k in r) if k not in cols]  # e.g. the swept keys
    cols = cols[:2] + extra + cols[2:]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow(["" if r.get(c) is None else (repr(r[c]) if isinstance(r[c], float) else r[c]) for c in cols])
    atomic_write_text(path, buf.getvalue())


def write_markdown(rows: Sequence[Mapping[str, Any]], columns: Sequence[str], digits: int = 4) -> list[str]:
    """A Markdown table (list of lines)."""
    out = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        out.append("| " + " | ".join(fmt(r.get(c), digits) for c in columns) + " |")
    return out
