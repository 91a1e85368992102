"""The landing folder: which files wait there, and which machines each one mentions.

Only the ``machine_id`` column is read (cheaply), to route a file to the machine partitions it
feeds. Whether the file is valid is decided later, by the ingest itself: a file whose machine
ids cannot be read is routed to the quarantine asset, which refuses it with the reader's reason.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

#: File endings the ingest reads (format v1: CSV or Parquet).
V1_SUFFIXES = (".csv", ".parquet")


@dataclass(frozen=True)
class LandingFile:
    """A v1 file waiting in the landing folder."""

    path: str
    size: int
    mtime_ns: int
    machines: tuple[str, ...]

    @property
    def stamp(self) -> str:
        """Changes whenever the file is replaced or rewritten."""
        return f"{self.size}:{self.mtime_ns}"


def _machine_ids(path: Path) -> tuple[str, ...]:
    try:
        if path.suffix.lower() == ".parquet":
            column = pq.read_table(path, columns=["machine_id"]).column(0)
        else:
            column = pacsv.read_csv(
                path,
                convert_options=pacsv.ConvertOptions(
                    include_columns=["machine_id"], column_types={"machine_id": pa.string()}
                ),
            ).column(0)
        values = pc.unique(column.cast(pa.string())).drop_null().to_pylist()
    except (pa.ArrowException, OSError, KeyError):
        return ()
    return tuple(sorted(v for v in values if v))


def v1_files(folder: str | Path) -> list[Path]:
    """Every v1 file below ``folder`` (recursively), sorted by path."""
    root = Path(folder)
    if not root.exists():
        return []
    return sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in V1_SUFFIXES)


def scan(folder: str | Path, known: dict[str, str] | None = None) -> list[LandingFile]:
    """Files below ``folder`` that are new or changed with respect to ``known``.

    Parameters
    ----------
    folder : the landing folder.
    known : ``{path: stamp}`` of files already routed (the sensor's cursor); ``None`` = all files.
    """
    known = known or {}
    out = []
    for path in v1_files(folder):
        st = path.stat()
        stamp = f"{st.st_size}:{st.st_mtime_ns}"
        if known.get(str(path)) == stamp:
            continue
        out.append(LandingFile(str(path), st.st_size, st.st_mtime_ns, _machine_ids(path)))
    return out


def files_for_machine(folder: str | Path, machine_id: str) -> list[str]:
    """Every file below ``folder`` that mentions ``machine_id``."""
    return [f.path for f in scan(folder) if machine_id in f.machines]


def run_key(machine_id: str, files: list[LandingFile]) -> str:
    """A run key that is the same for the same machine and the same file versions."""
    digest = hashlib.sha256(
        json.dumps(sorted((f.path, f.stamp) for f in files)).encode()
    ).hexdigest()[:16]
    return f"{machine_id}:{digest}"
