"""Recordings: the one trajectory format for simulated and real runs.

A recording is a table with a time column ``t`` (s, strictly increasing), the commanded thrust columns
``T_port, T_stbd, T_fore, T_aft`` (N, required) and any subset of the measured channels
``u v w p q r x y z phi theta psi`` (SNAME, SI, radians; missing samples empty/NaN). Other columns are kept
as ``extra`` (e.g. a commanded depth or reward terms). Files: CSV or Parquet, with an optional JSON sidecar
``NAME.json`` beside ``NAME.csv`` holding ``ballast_N`` (W - B, default 0), optional ``initial_state``
(``{"eta": [6], "nu": [6]}``) and any other metadata.

Reading never modifies the input; writing is atomic (temporary file + rename). Readers are looked up by file
suffix in :data:`READERS`, so other formats (rosbag2/MCAP) can be added without touching callers.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_write_bytes, atomic_write_text

__all__ = [
    "CHANNELS",
    "COLUMNS",
    "READERS",
    "THRUST_COLUMNS",
    "Recording",
    "RecordingError",
    "atomic_write_bytes",
    "atomic_write_text",
    "read_recording",
]

NU_CHANNELS = ("u", "v", "w", "p", "q", "r")
ETA_CHANNELS = ("x", "y", "z", "phi", "theta", "psi")
CHANNELS: tuple[str, ...] = NU_CHANNELS + ETA_CHANNELS
THRUST_COLUMNS: tuple[str, ...] = ("T_port", "T_stbd", "T_fore", "T_aft")
COLUMNS: tuple[str, ...] = ("t",) + CHANNELS + THRUST_COLUMNS
ANGLE_CHANNELS = ("phi", "theta", "psi")
UNITS: dict[str, str] = {
    "t": "s", "u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "x": "m", "y": "m", "z": "m", "phi": "rad", "theta": "rad", "psi": "rad",
    "T_port": "N", "T_stbd": "N", "T_fore": "N", "T_aft": "N",
}
# |value| beyond which a channel cannot be in SI for this vehicle
_PLAUSIBLE = {"u": 5.0, "v": 5.0, "w": 5.0, "p": 20.0, "q": 20.0, "r": 20.0, "T": 100.0}


class RecordingError(ValueError):
    """A recording that cannot be used; the message names file, column and row."""


@dataclass
class Recording:
    """A trajectory: time, commanded thrust, measured channels (NaN = not measured) and metadata."""

    t: np.ndarray  # (T,)
    thrust: np.ndarray  # (T, 4) N
    channels: dict[str, np.ndarray]  # name -> (T,), only the channels present
    meta: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    name: str = "recording"

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        self.thrust = np.asarray(self.thrust, dtype=float).reshape(len(self.t), 4)
        for k in list(self.channels):
            if k not in CHANNELS:
                raise RecordingError(f"{self.name}: unknown channel {k!r}; channels are {list(CHANNELS)}")
            self.channels[k] = np.asarray(self.channels[k], dtype=float)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_states(
        cls,
        t: np.ndarray,
        eta: np.ndarray,
        nu: np.ndarray,
        thrust: np.ndarray,
        *,
        meta: Mapping[str, Any] | None = None,
        extra: Mapping[str, np.ndarray] | None = None,
        name: str = "recording",
    ) -> Recording:
        ch = {k: np.asarray(nu)[:, i] for i, k in enumerate(NU_CHANNELS)}
        ch.update({k: np.asarray(eta)[:, i] for i, k in enumerate(ETA_CHANNELS)})
        return cls(np.asarray(t), np.asarray(thrust), ch, dict(meta or {}), dict(extra or {}), name)

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return len(self.t)

    def __getitem__(self, key: str) -> np.ndarray:
        if key == "t":
            return self.t
        if key in THRUST_COLUMNS:
            return self.thrust[:, THRUST_COLUMNS.index(key)]
        if key in self.channels:
            return self.channels[key]
        if key in self.extra:
            return self.extra[key]
        raise KeyError(f"{self.name}: no column {key!r}; present: {self.columns}")

    @property
    def columns(self) -> list[str]:
        return ["t", *[c for c in CHANNELS if c in self.channels], *THRUST_COLUMNS, *self.extra]

    @property
    def measured(self) -> list[str]:
        """Channels with at least one finite sample."""
        return [c for c in CHANNELS if c in self.channels and np.any(np.isfinite(self.channels[c]))]

    @property
    def ballast(self) -> float:
        return float(self.meta.get("ballast_N", 0.0))

    def eta(self) -> np.ndarray:
        """(T, 6) earth-fixed state; NaN where not measured."""
        return np.stack([self.channels.get(k, np.full(len(self), np.nan)) for k in ETA_CHANNELS], axis=-1)

    def nu(self) -> np.ndarray:
        """(T, 6) body velocities; NaN where not measured."""
        return np.stack([self.channels.get(k, np.full(len(self), np.nan)) for k in NU_CHANNELS], axis=-1)

    def select(self, channels: list[str]) -> Recording:
        """A copy keeping only some measured channels (the others become unmeasured)."""
        unknown = set(channels) - set(CHANNELS)
        if unknown:
            raise RecordingError(f"{self.name}: unknown channel(s) {sorted(unknown)}")
        ch = {k: v.copy() for k, v in self.channels.items() if k in channels}
        return Recording(self.t.copy(), self.thrust.copy(), ch, dict(self.meta), dict(self.extra), self.name)

    # ------------------------------------------------------------------ writing
    def to_table(self) -> dict[str, np.ndarray]:
        return {c: self[c] for c in self.columns}

    def to_csv(self, path: str | Path, *, sidecar: bool = True) -> Path:
        path = Path(path)
        cols = self.columns
        data = np.column_stack([self[c] for c in cols])
        lines = [",".join(cols)]
        for row in data:
            lines.append(",".join("" if not math.isfinite(v) else repr(float(v)) for v in row))
        atomic_write_text(path, "\n".join(lines) + "\n")
        if sidecar and self.meta:
            atomic_write_text(path.with_suffix(".json"), json.dumps(self.meta, indent=2, default=_json_default))
        return path

    def to_parquet(self, path: str | Path, *, sidecar: bool = True) -> Path:
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = Path(path)
        table = pa.table({c: self[c] for c in self.columns})
        import io

        buf = io.BytesIO()
        pq.write_table(table, buf)
        atomic_write_bytes(path, buf.getvalue())
        if sidecar and self.meta:
            atomic_write_text(path.with_suffix(".json"), json.dumps(self.meta, indent=2, default=_json_default))
        return path

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        if path.suffix == ".parquet":
            return self.to_parquet(path)
        if path.suffix == ".csv":
            return self.to_csv(path)
        raise RecordingError(f"{path}: unsupported recording suffix {path.suffix!r} (use .csv or .parquet)")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot serialise {type(o).__name__}")


# ---------------------------------------------------------------------- reading
def _read_csv_columns(path: Path) -> dict[str, np.ndarray]:
    text = path.read_text(encoding="utf-8")
    rows = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise RecordingError(f"{path}: file is empty")
    header = [h.strip() for h in rows[0].split(",")]
    dup = {h for h in header if header.count(h) > 1}
    if dup:
        raise RecordingError(f"{path}: duplicated column(s) {sorted(dup)}")
    cols: dict[str, list[float]] = {h: [] for h in header}
    for i, ln in enumerate(rows[1:], start=2):
        cells = ln.split(",")
        if len(cells) != len(header):
            raise RecordingError(f"{path}: row {i} has {len(cells)} fields, the header has {len(header)}")
        for h, c in zip(header, cells, strict=True):
            c = c.strip()
            if c == "" or c.lower() == "nan":
                cols[h].append(math.nan)
                continue
            try:
                cols[h].append(float(c))
            except ValueError:
                raise RecordingError(f"{path}: column {h!r}, row {i}: {c!r} is not a number") from None
    return {h: np.asarray(v, dtype=float) for h, v in cols.items()}


def _read_parquet_columns(path: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {
        name: np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=float)
        for name in table.column_names
    }


def _read_bag_columns(path: Path) -> dict[str, np.ndarray]:
    from .rosbag import read_bag_columns  # ROS 2 bags: autolycus_mj/rosbag.py (mapping, frames, resampling)

    return read_bag_columns(path)


def _read_bag_meta(path: Path) -> dict[str, Any]:
    from .rosbag import read_bag_meta

    return read_bag_meta(path)


_read_bag_columns.read_meta = _read_bag_meta  # type: ignore[attr-defined]  # metadata for bags without a sidecar

# key: the file suffix; "/" is a directory (a rosbag2 bag directory with metadata.yaml). A reader may carry
# ``read_meta(path) -> dict``, used when there is no JSON sidecar.
READERS: dict[str, Callable[[Path], dict[str, np.ndarray]]] = {
    ".csv": _read_csv_columns,
    ".parquet": _read_parquet_columns,
    ".mcap": _read_bag_columns,
    ".db3": _read_bag_columns,
    "/": _read_bag_columns,
}


def read_sidecar(path: Path) -> dict[str, Any]:
    side = path.with_suffix(".json")
    if not side.exists():
        return {}
    try:
        meta = json.loads(side.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise RecordingError(f"{side}: malformed JSON sidecar: {exc}") from None
    if not isinstance(meta, dict):
        raise RecordingError(f"{side}: sidecar must be a JSON object, got {type(meta).__name__}")
    if "ballast_N" in meta:
        b = meta["ballast_N"]
        if isinstance(b, bool) or not isinstance(b, int | float) or not math.isfinite(b):
            raise RecordingError(f"{side}: ballast_N = {b!r} must be a finite number (N)")
    if "initial_state" in meta:
        st = meta["initial_state"]
        ok = isinstance(st, dict) and all(
            isinstance(st.get(k), list) and len(st[k]) == 6 for k in st
        ) and set(st) <= {"eta", "nu"}
        if not ok:
            raise RecordingError(
                f"{side}: initial_state must be {{\"eta\": [6 numbers], \"nu\": [6 numbers]}}, got {st!r}"
            )
    return meta


def read_recording(path: str | Path, *, min_samples: int = 2) -> Recording:
    """Read and validate a recording (CSV, Parquet or a ROS 2 bag, plus its JSON sidecar)."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: file does not exist")
    reader = READERS.get("/" if path.is_dir() else path.suffix.lower())
    if reader is None:
        raise RecordingError(f"{path}: no reader for suffix {path.suffix!r}; known: {sorted(READERS)}")
    cols = reader(path)
    missing = [c for c in ("t", *THRUST_COLUMNS) if c not in cols]
    if missing:
        raise RecordingError(f"{path}: missing required column(s) {missing} (need t and {list(THRUST_COLUMNS)})")
    t = cols["t"]
    n = len(t)
    if n < min_samples:
        raise RecordingError(f"{path}: only {n} sample(s); at least {min_samples} are needed")
    if not np.all(np.isfinite(t)):
        i = int(np.argmax(~np.isfinite(t)))
        raise RecordingError(f"{path}: column 't', row {i + 2}: time is missing")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        kind = "duplicated" if dt[i] == 0 else "decreasing"
        raise RecordingError(f"{path}: column 't', row {i + 3}: time {t[i + 1]} is {kind} (previous {t[i]})")
    thrust = np.column_stack([cols[c] for c in THRUST_COLUMNS])
    bad = ~np.isfinite(thrust)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise RecordingError(f"{path}: column {THRUST_COLUMNS[c]!r}, row {r + 2}: thrust is missing")
    if np.abs(thrust).max() > _PLAUSIBLE["T"]:
        r, c = np.unravel_index(np.argmax(np.abs(thrust)), thrust.shape)
        raise RecordingError(
            f"{path}: column {THRUST_COLUMNS[c]!r}, row {r + 2}: thrust {thrust[r, c]} N is implausible "
            f"(|T| > {_PLAUSIBLE['T']} N; thrust must be in newtons)"
        )
    channels = {k: cols[k] for k in CHANNELS if k in cols}
    for k in ANGLE_CHANNELS:
        if k in channels:
            a = channels[k]
            lim = 2 * math.pi + 0.5 if k != "psi" else 1e9
            peak = np.nanmax(np.abs(a), initial=0.0)
            jumps = np.nanmax(np.abs(np.diff(a)), initial=0.0)
            if peak > lim or (k != "psi" and peak > 3.5 and jumps > 1.0):
                i = int(np.nanargmax(np.abs(a)))
                raise RecordingError(
                    f"{path}: column {k!r}, row {i + 2}: {a[i]} looks like degrees; angles must be in radians"
                )
    for k in ("phi", "theta"):
        if k in channels and np.nanmax(np.abs(channels[k]), initial=0.0) > math.pi / 2 + 0.2:
            i = int(np.nanargmax(np.abs(channels[k])))
            warnings.warn(
                f"{path}: column {k!r}, row {i + 2}: {channels[k][i]:.3f} rad is a large attitude "
                f"(degrees would be far larger; check units)",
                stacklevel=2,
            )
    if "psi" in channels:
        psi = channels["psi"]
        steps = np.abs(np.diff(psi[np.isfinite(psi)]))
        if steps.size and np.nanmax(np.abs(psi)) > 2 * math.pi + 0.5 and np.nanmedian(steps) > 0.05:
            raise RecordingError(f"{path}: column 'psi' looks like degrees; angles must be in radians")
    for k in ("u", "v", "w", "p", "q", "r"):
        if k in channels and np.nanmax(np.abs(channels[k]), initial=0.0) > _PLAUSIBLE[k]:
            i = int(np.nanargmax(np.abs(channels[k])))
            raise RecordingError(
                f"{path}: column {k!r}, row {i + 2}: {channels[k][i]} {UNITS[k]} cannot be right for this vehicle"
            )
    extra = {k: v for k, v in cols.items() if k not in COLUMNS}
    meta = read_sidecar(path)
    if not meta and hasattr(reader, "read_meta"):
        meta = reader.read_meta(path)
    return Recording(t.copy(), thrust, {k: v.copy() for k, v in channels.items()}, meta, extra, path.stem)
