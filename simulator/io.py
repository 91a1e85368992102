"""Writers for v1 measurement files (CSV or Parquet by extension)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

#: Timestamps are written to the millisecond (the simulator's time resolution).
TIMESTAMP_UNIT = "ms"


def format_timestamps(ts: pa.Array, utc_offset_minutes: int = 0) -> pa.Array:
    """ISO 8601 strings with explicit UTC offset, e.g. '2026-03-01T16:00:00.123+08:00'.

    ts : timestamp array (UTC instants). The instants are unchanged: local time + offset.
    """
    if pa.types.is_timestamp(ts.type):
        us = ts.cast(pa.timestamp("us", tz="UTC")).cast(pa.int64()).to_numpy(zero_copy_only=False)
    else:
        raise TypeError(f"measured_at must be a timestamp column, got {ts.type}")
    local = (us + np.int64(utc_offset_minutes) * 60_000_000).astype("datetime64[us]")
    text = np.datetime_as_string(local, unit=TIMESTAMP_UNIT)
    sign = "+" if utc_offset_minutes >= 0 else "-"
    h, m = divmod(abs(int(utc_offset_minutes)), 60)
    return pa.array(np.char.add(text, f"{sign}{h:02d}:{m:02d}").astype(object), pa.string())


def write_v1(table: pa.Table, path: str | os.PathLike, *, utc_offset_minutes: int = 0) -> Path:
    """Write a v1 point table to ``path``: Parquet if it ends with '.parquet', CSV if '.csv'.

    CSV: UTF-8, comma, header row; ``measured_at`` as ISO 8601 local time with the given UTC offset
    (minutes, e.g. 480 -> '+08:00'); floats in shortest round-trip form (exact to the last bit,
    far finer than the 1e-4 µm asked for). Parquet: the table as is (UTC timestamps).
    The file is written to a temporary name then renamed, so a reader never sees half a file.
    Returns the path.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise ValueError(f"{path}: file extension must be .csv or .parquet, got {suffix!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    if suffix == ".parquet":
        pq.write_table(table, tmp)
    else:
        i = table.schema.get_field_index("measured_at")
        out = table.set_column(i, "measured_at", format_timestamps(table.column("measured_at").combine_chunks(),
                                                                    utc_offset_minutes))
        opts = pacsv.WriteOptions(include_header=True, delimiter=",", quoting_style="needed",
                                  quoting_header="none")
        pacsv.write_csv(out, tmp, write_options=opts)
    os.replace(tmp, path)
    return path
