"""A sweep's results: the DataFrame from its rows, and its ``.parquet``/``.csv`` files."""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dampstab._io import CSV_MAX_BYTES, atomic_write, check_output_file, read_limited
from dampstab._validation import InvalidParameterError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["FORMATS", "read_results", "results_format", "write_results"]

#: Output formats of :func:`write_results`, by file suffix.
FORMATS = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv"}


def _frame(
    paths: Sequence[str],
    points: Sequence[tuple[float, ...]],
    rows: Mapping[int, Mapping[str, Any]],
    columns: Mapping[str, str],
) -> pd.DataFrame:
    import pandas as pd  # the optional sweep extra

    order = sorted(rows)
    records = []
    for i in order:
        record = dict(zip(paths, points[i], strict=True))
        record.update(rows[i])
        records.append([record.get(c) for c in columns])
    frame = pd.DataFrame(records, columns=list(columns), dtype=object)
    frame = frame.astype(dict(columns))
    if len(order) != len(points):
        frame.index = pd.Index(order, dtype="int64")
    return frame


def results_format(path: str | os.PathLike[str]) -> str:
    """The format of a results file by its suffix: ``"parquet"`` or ``"csv"``."""
    suffix = Path(os.fspath(path)).suffix.lower()
    if suffix not in FORMATS:
        raise InvalidParameterError(
            f"sweep results: unknown file type {suffix or '(none)'!r} of {os.fspath(path)!r}; "
            f"use one of: {', '.join(FORMATS)}"
        )
    return FORMATS[suffix]


def write_results(frame: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Write a sweep's DataFrame to ``path`` (``.parquet``/``.pq`` or ``.csv``), atomically.

    The previous file stays until the new one is complete (:func:`dampstab._io.atomic_write`);
    only a regular file is written. The index is not written (the parameter columns
    identify the points).

    Returns
    -------
    Path
        Where it was written.
    """
    kind = results_format(path)
    dest = check_output_file(path, what="sweep results")
    if kind == "parquet":
        with atomic_write(dest, "wb") as fh:
            frame.to_parquet(fh, index=False)
    else:
        with atomic_write(dest, "w", newline="") as fh:
            frame.to_csv(fh, index=False, lineterminator="\n")
    return dest


def read_results(path: str | os.PathLike[str]) -> pd.DataFrame:
    """Read what :func:`write_results` wrote, with the column dtypes of :func:`sweep`.

    A CSV's floats are parsed exactly (pandas' round-trip parser) and only an empty
    field is missing, so a force named ``"NA"`` stays a name.
    """
    import pandas as pd  # the optional sweep extra

    kind = results_format(path)
    if kind == "parquet":
        return pd.read_parquet(path)

    data = read_limited(path, CSV_MAX_BYTES, "sweep results")
    header = pd.read_csv(io.BytesIO(data), nrows=0).columns
    dtypes = {}
    for name in header:
        if name.startswith(("step_kind[",)) or name in ("limited_by", "recommended", "error"):
            dtypes[name] = "string"
        elif name.startswith("regime_count["):
            dtypes[name] = "Int64"
        else:
            dtypes[name] = "float64"
    # exact float parsing: the default from pandas 3 on (which deprecates the option)
    exact = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}
    return pd.read_csv(
        io.BytesIO(data),
        dtype=dtypes,
        keep_default_na=False,
        na_values=[""],
        **exact,
    )
