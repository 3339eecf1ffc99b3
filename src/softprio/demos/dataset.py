"""A set of kinesthetic demonstrations of one point, with validation, CSV/NPZ input and output, planar embedding.

A demonstration is the recorded path of one point of the robot (end effector or elbow) while a person guides it:
positions p_k, shape (T, d) [m], d = 2 (planar) or 3, at strictly increasing times t_k, shape (T,) [s]. Each
demonstration has its own length T and its own speed. A :class:`DemonstrationSet` holds at least
:data:`MIN_DEMONSTRATIONS` of them, all of the same dimension, each with at least :data:`MIN_SAMPLES` finite
samples. When no times are given, samples are taken :data:`DEFAULT_DT` seconds apart.

File formats (:func:`load_demonstrations` / :func:`save_demonstrations`, also ``DemonstrationSet.load``/``.save``):

* **CSV, one file**: a header row naming the columns, then one sample per row. Columns ``x, y`` and, for 3-D data,
  ``z`` are required; ``t`` [s] is optional (missing: samples :data:`DEFAULT_DT` apart); ``demo`` (any label) is
  optional and groups rows into demonstrations in order of first appearance. Column order is free, names are
  case-insensitive, any other column is an error. Without a ``demo`` column the file holds one demonstration.
* **CSV, a directory**: every ``*.csv`` file in it (natural sort order: ``demo2`` before ``demo10``) is read as
  above; a demonstration's id is the file stem (``stem/label`` when the file has a ``demo`` column).
* **NPZ**: arrays ``positions_<i>`` (T_i, d) and optional ``times_<i>`` (T_i,) for i = 0..n-1, optional ``ids``
  (n,) of strings. Written by :func:`save_demonstrations` with ``numpy.savez_compressed``; read without pickle.

Errors are :class:`~softprio.errors.DemonstrationError` and name the file, the demonstration and the problem
(with the line for CSV files).
"""

from __future__ import annotations

import csv
import difflib
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.demos.phase import align_to_reference, dtw_path, resample
from softprio.errors import DemonstrationError, InputError
from softprio.npzio import read_npz

FloatArray = NDArray[np.float64]

__all__ = [
    "DEFAULT_DT",
    "MIN_DEMONSTRATIONS",
    "MIN_SAMPLES",
    "DemonstrationSet",
    "as_demonstration_set",
    "load_demonstrations",
    "save_demonstrations",
]

MIN_DEMONSTRATIONS = 2
"""Fewest demonstrations a set may hold: GMR and the spread of the set need at least two."""

MIN_SAMPLES = 5
"""Fewest samples a demonstration may have: fewer cannot describe a path that is resampled and clustered."""

DEFAULT_DT = 0.01
"""Sample period [s] assumed when a demonstration comes without times (100 Hz, a typical teaching rate)."""

SUPPORTED_DIMS = (2, 3)

_CSV_COLUMNS = ("demo", "t", "x", "y", "z")
_SAFE_ID = re.compile(r"^[A-Za-z0-9_.\-]+$")


@dataclass(frozen=True)
class _RawDemo:
    """One demonstration as read, before validation; ``lines`` are the CSV line numbers of its samples."""

    demo_id: str
    positions: FloatArray
    times: FloatArray | None
    source: str
    lines: NDArray[np.intp] | None = None


def _same(a: FloatArray, b: FloatArray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a, b))


def _readonly(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


class DemonstrationSet:
    """An immutable set of demonstrations of one point.

    Build one with :meth:`from_arrays` or :meth:`load`. Iterating yields the position arrays (T_i, d) [m];
    ``len()`` is the number of demonstrations; ``ds[i]`` is the positions of demonstration i.

    Attributes:
        positions: tuple of read-only arrays (T_i, d) [m].
        times: tuple of read-only arrays (T_i,) [s], strictly increasing (not necessarily starting at 0).
        ids: tuple of unique labels, one per demonstration (``"0"``, ``"1"``, ... by default).
        sources: where each demonstration came from (a file name, or ``"<arrays>"``), used in error messages.
    """

    __slots__ = ("_ids", "_positions", "_sources", "_times")
    __hash__ = None  # type: ignore[assignment]

    def __init__(self, raw: Sequence[_RawDemo], source: str) -> None:
        """Validate raw demonstrations; use :meth:`from_arrays` or :meth:`load` instead of calling this."""
        if len(raw) < MIN_DEMONSTRATIONS:
            raise DemonstrationError(f"{source}: need at least {MIN_DEMONSTRATIONS} demonstrations, got {len(raw)}")
        seen: dict[str, int] = {}
        positions: list[FloatArray] = []
        times: list[FloatArray] = []
        dim0: int | None = None
        for i, demo in enumerate(raw):
            where = f"{demo.source}: demonstration {i} (id {demo.demo_id!r})"
            if demo.demo_id in seen:
                raise DemonstrationError(f"{where}: id already used by demonstration {seen[demo.demo_id]}")
            seen[demo.demo_id] = i
            p, t = _validate_demo(demo, where)
            if dim0 is None:
                dim0 = p.shape[1]
            elif p.shape[1] != dim0:
                raise DemonstrationError(
                    f"{where}: has dimension {p.shape[1]} but demonstration 0 (id {raw[0].demo_id!r}) "
                    f"has dimension {dim0}; all demonstrations must have the same dimension"
                )
            positions.append(_readonly(p))
            times.append(_readonly(t))
        self._positions = tuple(positions)
        self._times = tuple(times)
        self._ids = tuple(d.demo_id for d in raw)
        self._sources = tuple(d.source for d in raw)

    # ----------------------------------------------------------------------------------------------- construction
    @classmethod
    def from_arrays(
        cls,
        arrays: Sequence[ArrayLike],
        times: Sequence[ArrayLike | None] | None = None,
        *,
        ids: Sequence[str] | None = None,
        dt: float = DEFAULT_DT,
    ) -> DemonstrationSet:
        """Build a set from position arrays.

        Args:
            arrays: one array per demonstration, shape (T_i, d) [m], d = 2 or 3; lengths may differ.
            times: optional, one array (T_i,) [s] per demonstration, strictly increasing (an entry may be
                ``None``); default: samples ``dt`` apart starting at 0.
            ids: optional unique labels; default ``"0"``, ``"1"``, ...
            dt: sample period [s] for demonstrations without times, > 0.

        Raises:
            DemonstrationError: fewer than 2 demonstrations, too few samples, non-finite values, mixed or
                unsupported dimensions, times of the wrong length or not strictly increasing.
        """
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise InputError(f"dt must be a finite number > 0 [s], got {dt!r}")
        if isinstance(arrays, np.ndarray) and arrays.ndim == 2:
            raise DemonstrationError(
                f"<arrays>: got one array of shape {arrays.shape}; pass a list of arrays, one per demonstration"
            )
        if arrays is None or isinstance(arrays, str | bytes) or not hasattr(arrays, "__iter__"):
            raise DemonstrationError(f"<arrays>: expected a list of position arrays, one per demonstration, got "
                                     f"{arrays!r}")
        arrays = list(arrays)
        n = len(arrays)
        if times is not None and len(times) != n:
            raise DemonstrationError(f"<arrays>: got {n} position arrays but {len(times)} time arrays")
        if ids is not None and len(ids) != n:
            raise DemonstrationError(f"<arrays>: got {n} position arrays but {len(ids)} ids")
        raw = []
        for i, a in enumerate(arrays):
            demo_id = str(ids[i]) if ids is not None else str(i)
            where = f"<arrays>: demonstration {i} (id {demo_id!r})"
            p = _as_float_array(a, where, "positions")
            t_in = times[i] if times is not None else None
            if t_in is None:
                t = dt * np.arange(p.shape[0], dtype=float) if p.ndim >= 1 else np.zeros(0)
            else:
                t = _as_float_array(t_in, where, "times")
            raw.append(_RawDemo(demo_id, p, t, "<arrays>"))
        return cls(raw, "<arrays>")

    @classmethod
    def load(cls, path: str | Path) -> DemonstrationSet:
        """Read a set from a ``.csv`` file, a directory of ``.csv`` files or a ``.npz`` file (see module docs)."""
        return load_demonstrations(path)

    def save(self, path: str | Path) -> Path:
        """Write the set to ``path``: ``.csv`` (one file, ``demo`` column), ``.npz``, or no suffix (a directory
        with one ``<id>.csv`` per demonstration). Returns the path written. Floats are written exactly (repr)."""
        return save_demonstrations(self, path)

    # ------------------------------------------------------------------------------------------------- accessors
    @property
    def positions(self) -> tuple[FloatArray, ...]:
        """Positions of each demonstration, read-only arrays (T_i, d) [m]."""
        return self._positions

    @property
    def times(self) -> tuple[FloatArray, ...]:
        """Times of each demonstration, read-only arrays (T_i,) [s]."""
        return self._times

    @property
    def ids(self) -> tuple[str, ...]:
        """Unique label of each demonstration."""
        return self._ids

    @property
    def sources(self) -> tuple[str, ...]:
        """Origin of each demonstration (file name or ``"<arrays>"``)."""
        return self._sources

    @property
    def dim(self) -> int:
        """Dimension d of the positions (2 or 3)."""
        return int(self._positions[0].shape[1])

    @property
    def lengths(self) -> tuple[int, ...]:
        """Number of samples T_i of each demonstration."""
        return tuple(int(p.shape[0]) for p in self._positions)

    @property
    def durations(self) -> FloatArray:
        """Duration t_last - t_first of each demonstration, shape (n,) [s]."""
        return np.array([t[-1] - t[0] for t in self._times])

    def __len__(self) -> int:
        return len(self._positions)

    def __iter__(self) -> Iterator[FloatArray]:
        return iter(self._positions)

    def __getitem__(self, index: int) -> FloatArray:
        return self._positions[index]

    def __eq__(self, other: object) -> bool:
        """Exact equality of ids, positions and times (sources are ignored)."""
        if not isinstance(other, DemonstrationSet):
            return NotImplemented
        return (
            len(self) == len(other)
            and self._ids == other._ids
            and all(_same(a, b) for a, b in zip(self._positions, other._positions, strict=True))
            and all(_same(a, b) for a, b in zip(self._times, other._times, strict=True))
        )

    def __repr__(self) -> str:
        return f"DemonstrationSet(n={len(self)}, dim={self.dim}, lengths={list(self.lengths)})"

    # ---------------------------------------------------------------------------------------------- processing
    def resampled(self, n_steps: int) -> FloatArray:
        """Every demonstration phase-normalised (s in [0, 1], see :mod:`softprio.demos.phase`) and linearly
        resampled at ``n_steps`` equally spaced phases; shape (n, n_steps, d) [m]."""
        return np.stack([resample(p, t, n_steps) for p, t in zip(self._positions, self._times, strict=True)])

    def aligned(self, n_steps: int, reference: int | None = None) -> FloatArray:
        """Demonstrations resampled to ``n_steps`` phases, then warped by DTW onto a reference demonstration.

        Args:
            n_steps: number of phase steps (>= 2).
            reference: index of the reference demonstration; default :meth:`medoid_index` (the demonstration
                with the smallest summed DTW cost to all others).

        Returns:
            shape (n, n_steps, d) [m]; row ``reference`` is that demonstration itself, the others follow its timing.
        """
        stack = self.resampled(n_steps)
        ref = self.medoid_index(n_steps) if reference is None else int(reference)
        if not 0 <= ref < len(self):
            raise InputError(f"reference must be in 0..{len(self) - 1}, got {reference!r}")
        out = np.empty_like(stack)
        for i in range(len(self)):
            out[i] = stack[i] if i == ref else align_to_reference(stack[i], stack[ref])
        return out

    def medoid_index(self, n_steps: int = 100) -> int:
        """Index of the demonstration with the smallest summed DTW cost to all others (ties: the lowest index),
        computed on the demonstrations resampled to ``n_steps`` phases."""
        stack = self.resampled(n_steps)
        n = len(self)
        costs = np.zeros((n, n))
        for i in range(n):
            for j in range(i + 1, n):
                costs[i, j] = costs[j, i] = dtw_path(stack[i], stack[j]).cost
        return int(np.argmin(costs.sum(axis=1)))

    def embed_planar(self, transform: ArrayLike) -> DemonstrationSet:
        """Map planar (2-D) demonstrations onto a plane in the robot's workspace.

        A planar sample (x, y) is the point (x, y, 0) of the plane's frame; ``transform`` is the 4x4 homogeneous
        transform from that frame to the workspace (base) frame, so p_world = R[:, :2] @ (x, y) + o, with R its
        rotation (orthonormal, det +1) and o its translation [m]. Times and ids are kept.

        Returns:
            a 3-D :class:`DemonstrationSet`.
        """
        if self.dim != 2:
            raise DemonstrationError(f"embed_planar needs planar (2-D) demonstrations, this set has dim={self.dim}")
        T = _check_transform(transform)
        raw = [
            _RawDemo(i, p @ T[:3, :2].T + T[:3, 3], t, s)
            for i, p, t, s in zip(self._ids, self._positions, self._times, self._sources, strict=True)
        ]
        return DemonstrationSet(raw, "embed_planar")


def as_demonstration_set(demos: DemonstrationSet | Sequence[ArrayLike]) -> DemonstrationSet:
    """Return ``demos`` itself if it is a :class:`DemonstrationSet`, else ``DemonstrationSet.from_arrays(demos)``."""
    if isinstance(demos, DemonstrationSet):
        return demos
    return DemonstrationSet.from_arrays(demos)


# ------------------------------------------------------------------------------------------------- validation
def _as_float_array(a: ArrayLike, where: str, what: str) -> FloatArray:
    if a is None or isinstance(a, str | bytes):
        raise DemonstrationError(f"{where}: {what} are not numeric arrays, got {a!r}")
    try:
        return np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DemonstrationError(f"{where}: {what} are not numeric arrays ({exc})") from exc


def _sample_label(demo: _RawDemo, k: int) -> str:
    if demo.lines is not None:
        return f"line {int(demo.lines[k])}"
    return f"sample {k}"


def _validate_demo(demo: _RawDemo, where: str) -> tuple[FloatArray, FloatArray]:
    p = demo.positions
    if p.ndim != 2 or p.shape[1] not in SUPPORTED_DIMS:
        raise DemonstrationError(f"{where}: positions must have shape (T, 2) or (T, 3), got shape {p.shape}")
    if p.shape[0] < MIN_SAMPLES:
        raise DemonstrationError(f"{where}: has {p.shape[0]} samples, need at least {MIN_SAMPLES}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise DemonstrationError(
            f"{where}: non-finite position {p[k].tolist()} at {_sample_label(demo, k)} "
            f"({int(bad.sum())} non-finite samples)"
        )
    t = demo.times if demo.times is not None else DEFAULT_DT * np.arange(p.shape[0], dtype=float)
    if t.shape != (p.shape[0],):
        raise DemonstrationError(f"{where}: times must have shape ({p.shape[0]},) like the positions, got {t.shape}")
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        k = int(np.argmax(bad_t))
        raise DemonstrationError(f"{where}: non-finite time {float(t[k])} at {_sample_label(demo, k)}")
    steps = np.diff(t)
    if not (steps > 0).all():
        k = int(np.argmax(~(steps > 0))) + 1
        raise DemonstrationError(
            f"{where}: times must be strictly increasing, but t={float(t[k])!r} at {_sample_label(demo, k)} "
            f"follows t={float(t[k - 1])!r}"
        )
    return p, t


def _check_transform(transform: ArrayLike) -> FloatArray:
    T = np.asarray(transform, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InputError(f"transform must be a finite 4x4 homogeneous matrix, got shape {T.shape}")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(f"transform's last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
        raise InputError("transform's rotation part must be orthonormal with determinant +1")
    return T


# ------------------------------------------------------------------------------------------------------- CSV
def _natural_key(path: Path) -> list[object]:
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", path.stem)]


def _parse_header(cells: list[str], source: str, line: int) -> list[str]:
    names = [c.strip().lower() for c in cells]
    if all(_is_number(c) for c in names):
        raise DemonstrationError(
            f"{source}: line {line}: a header row naming the columns is required "
            f"(e.g. 't,x,y,z'), but the first row looks like data: {cells}"
        )
    for k, name in enumerate(names):
        if name not in _CSV_COLUMNS:
            close = difflib.get_close_matches(name, _CSV_COLUMNS, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise DemonstrationError(
                f"{source}: line {line}: unknown column {cells[k].strip()!r} "
                f"(expected t, x, y, z and optionally demo){hint}"
            )
        if names.index(name) != k:
            raise DemonstrationError(f"{source}: line {line}: column {name!r} appears twice")
    missing = [c for c in ("x", "y") if c not in names]
    if missing:
        raise DemonstrationError(
            f"{source}: line {line}: missing column(s) {', '.join(repr(m) for m in missing)} "
            f"(have {', '.join(repr(n) for n in names)}; need x, y, optionally z, t and demo)"
        )
    return names


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_csv(path: Path, id_prefix: str | None) -> list[_RawDemo]:
    """Read one CSV file into raw demonstrations; ``id_prefix`` set means ids are ``prefix`` or ``prefix/label``."""
    source = str(path)
    try:
        handle = path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise DemonstrationError(f"{source}: cannot open file ({exc.strerror})") from exc
    groups: dict[str, tuple[list[list[float]], list[float], list[int]]] = {}
    with handle:
        reader = csv.reader(handle)
        names: list[str] | None = None
        try:
            for cells in reader:
                line = reader.line_num
                if not any(c.strip() for c in cells):
                    continue
                if names is None:
                    names = _parse_header(cells, source, line)
                    coords = [c for c in ("x", "y", "z") if c in names]
                    col = {n: names.index(n) for n in names}
                    continue
                if len(cells) != len(names):
                    raise DemonstrationError(
                        f"{source}: line {line}: expected {len(names)} cells ({', '.join(names)}), got {len(cells)}"
                    )
                label = cells[col["demo"]].strip() if "demo" in col else ""
                if "demo" in col and not label:
                    raise DemonstrationError(f"{source}: line {line}: empty 'demo' cell")
                demo_id = _demo_id(path, id_prefix, label, "demo" in col)
                values: dict[str, float] = {}
                for name in [*coords, "t"] if "t" in col else coords:
                    text = cells[col[name]].strip()
                    try:
                        v = float(text)
                    except ValueError:
                        raise DemonstrationError(
                            f"{source}: line {line} (demonstration {demo_id!r}), column {name!r}: "
                            f"{text!r} is not a number"
                        ) from None
                    if not math.isfinite(v):
                        raise DemonstrationError(
                            f"{source}: line {line} (demonstration {demo_id!r}), column {name!r}: "
                            f"non-finite value {text!r}"
                        )
                    values[name] = v
                rows, ts, lines = groups.setdefault(demo_id, ([], [], []))
                rows.append([values[c] for c in coords])
                if "t" in values:
                    ts.append(values["t"])
                lines.append(line)
        except csv.Error as exc:
            raise DemonstrationError(f"{source}: line {reader.line_num}: malformed CSV ({exc})") from exc
        except UnicodeDecodeError as exc:
            raise DemonstrationError(f"{source}: not a UTF-8 text file ({exc.reason})") from exc
    if names is None:
        raise DemonstrationError(f"{source}: empty file; expected a header row (e.g. 't,x,y,z') and samples")
    if not groups:
        raise DemonstrationError(f"{source}: has a header but no samples")
    return [
        _RawDemo(
            demo_id,
            np.array(rows, dtype=float),
            np.array(ts, dtype=float) if ts else None,
            source,
            np.array(lines, dtype=np.intp),
        )
        for demo_id, (rows, ts, lines) in groups.items()
    ]


def _demo_id(path: Path, id_prefix: str | None, label: str, has_demo: bool) -> str:
    if id_prefix is None:
        return label if has_demo else path.stem
    return f"{id_prefix}/{label}" if has_demo else id_prefix


def _format_float(v: float) -> str:
    return repr(float(v))


def _write_csv(path: Path, dim: int, items: Sequence[tuple[str, FloatArray, FloatArray]], with_demo: bool) -> None:
    """Write (id, positions, times) items to one CSV file, with a ``demo`` column if ``with_demo``."""
    coords = ["x", "y", "z"][:dim]
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow((["demo"] if with_demo else []) + ["t", *coords])
        for demo_id, p, t in items:
            for k in range(p.shape[0]):
                cells = [_format_float(t[k])] + [_format_float(v) for v in p[k]]
                writer.writerow(([demo_id] if with_demo else []) + cells)


# ------------------------------------------------------------------------------------------------------- NPZ
_NPZ_KEY = re.compile(r"^(positions|times)_(\d+)$")


def _read_npz(path: Path) -> list[_RawDemo]:
    source = str(path)
    data = read_npz(path, source, DemonstrationError)
    unknown = [k for k in data if k != "ids" and not _NPZ_KEY.match(k)]
    if unknown:
        raise DemonstrationError(
            f"{source}: unknown array(s) {', '.join(repr(k) for k in unknown)} "
            f"(expected positions_<i>, optional times_<i>, ids)"
        )
    indices = sorted({int(m.group(2)) for k in data if (m := _NPZ_KEY.match(k))})
    n = len(indices)
    if indices != list(range(n)):
        raise DemonstrationError(f"{source}: demonstrations must be numbered 0..n-1, found indices {indices}")
    for i in indices:
        if f"positions_{i}" not in data:
            raise DemonstrationError(f"{source}: demonstration {i}: times_{i} without positions_{i}")
    if "ids" in data:
        ids_arr = data["ids"]
        if ids_arr.shape != (n,) or ids_arr.dtype.kind not in "US":
            raise DemonstrationError(
                f"{source}: 'ids' must be {n} strings, got dtype {ids_arr.dtype} and shape {ids_arr.shape}"
            )
        ids = [str(v) for v in ids_arr.tolist()]
    else:
        ids = [str(i) for i in range(n)]
    raw = []
    for i in indices:
        where = f"{source}: demonstration {i} (id {ids[i]!r})"
        p = data[f"positions_{i}"]
        if p.dtype.kind not in "fiu":
            raise DemonstrationError(f"{where}: positions_{i} has non-numeric dtype {p.dtype}")
        t = data.get(f"times_{i}")
        if t is not None and t.dtype.kind not in "fiu":
            raise DemonstrationError(f"{where}: times_{i} has non-numeric dtype {t.dtype}")
        raw.append(_RawDemo(ids[i], np.asarray(p, dtype=float), None if t is None else np.asarray(t, float), source))
    return raw


def _write_npz(path: Path, demos: DemonstrationSet) -> None:
    arrays: dict[str, np.ndarray] = {"ids": np.array(demos.ids, dtype=str)}
    for i, (p, t) in enumerate(zip(demos.positions, demos.times, strict=True)):
        arrays[f"positions_{i}"] = np.asarray(p)
        arrays[f"times_{i}"] = np.asarray(t)
    with path.open("wb") as handle:
        np.savez_compressed(handle, **arrays)  # type: ignore[arg-type]


# -------------------------------------------------------------------------------------------- public load/save
def load_demonstrations(path: str | Path) -> DemonstrationSet:
    """Read a :class:`DemonstrationSet` from ``path``, chosen by suffix: ``.csv`` file, ``.npz`` file, or a
    directory of ``.csv`` files (see the module docstring for the layouts).

    Raises:
        DemonstrationError: the path does not exist or has an unsupported type; a file is malformed (missing or
            unknown columns, non-numeric or non-finite cells, ...); the data fail validation.
    """
    if not isinstance(path, str | Path):
        raise DemonstrationError(f"a demonstration path must be a file or folder name, got {path!r}")
    path = Path(path)
    if path.is_dir():
        files = sorted((f for f in path.iterdir() if f.suffix.lower() == ".csv" and f.is_file()), key=_natural_key)
        if not files:
            raise DemonstrationError(f"{path}: directory holds no .csv files")
        raw = [demo for f in files for demo in _read_csv(f, id_prefix=f.stem)]
        return DemonstrationSet(raw, str(path))
    if not path.exists():
        raise DemonstrationError(f"{path}: no such file or directory")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return DemonstrationSet(_read_csv(path, id_prefix=None), str(path))
    if suffix == ".npz":
        return DemonstrationSet(_read_npz(path), str(path))
    raise DemonstrationError(f"{path}: unsupported file type {suffix!r} (expected .csv, .npz or a directory)")


def save_demonstrations(demos: DemonstrationSet, path: str | Path) -> Path:
    """Write ``demos`` to ``path``: ``.csv`` (one file with a ``demo`` column), ``.npz``, or a path without suffix
    (a directory, created if needed, with one ``<id>.csv`` per demonstration; ids must then be file-name safe and
    the directory must hold no other ``.csv`` files).

    Values are written exactly: CSV cells use Python's shortest round-trip float repr. Returns ``Path(path)``.
    """
    if not isinstance(demos, DemonstrationSet):
        raise InputError(f"save_demonstrations needs a DemonstrationSet, got {type(demos).__name__}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        _write_csv(path, demos.dim, list(zip(demos.ids, demos.positions, demos.times, strict=True)), with_demo=True)
    elif suffix == ".npz":
        _write_npz(path, demos)
    elif suffix == "":
        unsafe = [i for i in demos.ids if not _SAFE_ID.match(i)]
        if unsafe:
            raise InputError(f"ids {unsafe} cannot be file names; save to a single .csv or .npz file instead")
        path.mkdir(parents=True, exist_ok=True)
        names = {f"{i}.csv" for i in demos.ids}
        stale = sorted(f.name for f in path.iterdir() if f.suffix.lower() == ".csv" and f.name not in names)
        if stale:
            raise InputError(
                f"{path} already holds other .csv files {stale}, which load() would read as demonstrations; "
                "use an empty directory"
            )
        for item in zip(demos.ids, demos.positions, demos.times, strict=True):
            _write_csv(path / f"{item[0]}.csv", demos.dim, [item], with_demo=False)
    else:
        raise InputError(f"cannot save to {path}: use a .csv or .npz suffix, or no suffix for a directory")
    return path
