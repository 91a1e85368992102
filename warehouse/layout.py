"""Where Truerail keeps its data: home resolution and the storage layout.

This module is the single place that knows the on-disk layout (docs/DESIGN.md, "Storage layout")::

    home/
      landing/                                         drop folder watched by the Dagster sensor
      warehouse.duckdb                                 views + small tables
      points/machine_id=<M>/<run_id>-<hash12>.parquet  runs, written atomically (one file per
                                                       machine per ingested file; see ingest.py)
      models/<M>/v<NNNN>.json                          immutable model artefacts (content-hashed)
      rejected/<sha12>-<name>                          refused files as they came,
      rejected/<sha12>-<name>.reason.txt               ... with their reason
      dagster/                                         DAGSTER_HOME
      .writer.lock                                     fcntl lock serialising writer processes

Home resolution order: an explicit argument, else ``$TRUERAIL_HOME``, else ``./.truerail``
(contracts §3).  Paths are always made absolute, so that SQL views written into the DuckDB file
point at absolute Parquet paths (they are re-created on every write-open, so a moved home heals).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

#: Environment variable naming the home directory (contracts §3).
HOME_ENV = "TRUERAIL_HOME"
#: Default home, relative to the current working directory (contracts §3).
DEFAULT_HOME = ".truerail"

#: Identifier charset of machine_id and run_id (contracts §1).  Both appear in file names, so the
#: layout re-checks them even though schemas validates them: nothing outside this charset may ever
#: be turned into a path (no "/", no "..", no leading dot).
ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")

#: Number of hex digits of a content hash used in file names (DESIGN.md layout: ``<hash12>``).
HASH_PREFIX_LEN = 12

#: Suffix marking a file that is being written; such files are never referenced by the catalog and
#: are removed by ``recover()``.
TMP_SUFFIX = ".tmp"


def resolve_home(home: str | os.PathLike[str] | None = None) -> Path:
    """Return the absolute home directory.

    Parameters
    ----------
    home : str or path-like, optional
        Explicit home.  When ``None``: ``$TRUERAIL_HOME`` if set and non-empty, else
        ``./.truerail`` relative to the current working directory.

    Returns
    -------
    Path
        Absolute (not necessarily existing) path; ``~`` is expanded.
    """
    if home is None or str(home) == "":
        home = os.environ.get(HOME_ENV) or DEFAULT_HOME
    return Path(os.path.abspath(os.path.expanduser(os.fspath(home))))


def check_id(kind: str, value: str) -> str:
    """Return ``value`` if it is a valid machine_id / run_id, else raise ``ValueError``.

    ``kind`` names the field in the message (``"machine_id"`` or ``"run_id"``).
    """
    if not isinstance(value, str) or not ID_PATTERN.match(value):
        raise ValueError(
            f"invalid {kind} {value!r}: must match {ID_PATTERN.pattern} (contracts §1)"
        )
    return value


@dataclass(frozen=True)
class Layout:
    """The paths of one home (all absolute)."""

    home: Path

    @classmethod
    def resolve(cls, home: str | os.PathLike[str] | None = None) -> "Layout":
        return cls(resolve_home(home))

    # --- top level -------------------------------------------------------------------------
    @property
    def db_path(self) -> Path:
        return self.home / "warehouse.duckdb"

    @property
    def lock_path(self) -> Path:
        return self.home / ".writer.lock"

    @property
    def landing_dir(self) -> Path:
        return self.home / "landing"

    @property
    def points_dir(self) -> Path:
        return self.home / "points"

    @property
    def models_dir(self) -> Path:
        return self.home / "models"

    @property
    def rejected_dir(self) -> Path:
        return self.home / "rejected"

    @property
    def dagster_dir(self) -> Path:
        return self.home / "dagster"

    def ensure_dirs(self) -> None:
        """Create the home and its sub-folders (idempotent)."""
        for d in (self.home, self.landing_dir, self.points_dir, self.models_dir,
                  self.rejected_dir, self.dagster_dir):
            d.mkdir(parents=True, exist_ok=True)

    # --- points ----------------------------------------------------------------------------
    def machine_points_dir(self, machine_id: str) -> Path:
        return self.points_dir / f"machine_id={check_id('machine_id', machine_id)}"

    def run_file_rel(self, machine_id: str, run_id: str, content_hash: str,
                     n_more_runs: int = 0) -> str:
        """Path of a Parquet file of runs relative to home, POSIX separators (as in the catalog).

        One run: ``points/machine_id=<M>/<run_id>-<hash12>.parquet``; a file holding
        ``n_more_runs`` further runs (same machine, same ingest): ``<run_id>+<n>-<hash12>``.
        """
        check_id("machine_id", machine_id)
        check_id("run_id", run_id)
        more = f"+{int(n_more_runs)}" if n_more_runs else ""
        return (f"points/machine_id={machine_id}/"
                f"{run_id}{more}-{content_hash[:HASH_PREFIX_LEN]}.parquet")

    # --- models ----------------------------------------------------------------------------
    def machine_models_dir(self, machine_id: str) -> Path:
        return self.models_dir / check_id("machine_id", machine_id)

    def model_file_rel(self, machine_id: str, version: int) -> str:
        """Artefact path of model ``version`` of ``machine_id`` relative to home."""
        check_id("machine_id", machine_id)
        if int(version) < 1:
            raise ValueError(f"model version must be >= 1, got {version!r}")
        return f"models/{machine_id}/v{int(version):04d}.json"

    # --- rejected --------------------------------------------------------------------------
    def rejected_rel(self, sha256: str, name: str) -> str:
        """Where a refused file is kept, relative to home: ``rejected/<sha12>-<name>``."""
        safe = re.sub(r"[^A-Za-z0-9_.-]", "_", os.path.basename(name)) or "file"
        safe = safe.lstrip(".") or "file"
        return f"rejected/{sha256[:HASH_PREFIX_LEN]}-{safe}"

    @staticmethod
    def reason_rel(rejected_rel: str) -> str:
        return rejected_rel + ".reason.txt"

    # --- helpers ---------------------------------------------------------------------------
    def abs(self, rel: str) -> Path:
        """Absolute path of a home-relative POSIX path from the catalog."""
        return self.home.joinpath(*rel.split("/"))

    def rel(self, path: str | os.PathLike[str]) -> str:
        """Home-relative POSIX path of an absolute path inside home."""
        return Path(os.path.abspath(path)).relative_to(self.home).as_posix()
