"""Model registry: immutable, content-hashed model versions per machine.

A registered model is a JSON artefact ``models/<M>/v<NNNN>.json`` (written via temp file + fsync +
``os.replace``) plus a row in ``catalog_models`` (view ``model_versions``), committed in one
DuckDB transaction under the writer lock.  Versions are 1, 2, 3, ... per machine and never change.

``content_hash`` is the sha256 of the canonical JSON (sorted keys, no whitespace, strict JSON: no
NaN/inf) of the *content*: ``machine_id, method, model, run_ids (sorted), n_runs, noise_um, stats,
effects, parent_version``.  ``version`` and ``created_at`` are not content.

Idempotent re-runs: registering content identical to the machine's *latest* version returns that
version and writes nothing.  Identical content to an *older* version (after something else was
registered on top) is a new version: the registry records what was current when.

``load_model`` re-computes the hash of the artefact's content and compares it with the catalog's,
so a modified or truncated artefact is an error, never a silently different model.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from . import db
from .ingest import write_atomic_bytes
from .layout import Layout, check_id

#: ``format`` field of every artefact; bump when the artefact layout changes.
ARTIFACT_FORMAT = "truerail-model-v1"
#: Artefact keys that are the model's content (hashed); the rest is bookkeeping.
CONTENT_KEYS = ("machine_id", "method", "model", "run_ids", "n_runs", "noise_um", "stats",
                "effects", "parent_version")


def _before_model_commit(layout: Layout, machine_id: str, version: int) -> None:
    """Called after an artefact is durable and before its catalog row commits.  Does nothing;
    tests monkeypatch it to simulate a crash between the two steps."""


class UnknownModelError(LookupError):
    """No such machine or version in the registry."""


class ModelIntegrityError(RuntimeError):
    """A model artefact does not match the hash recorded when it was registered."""


def _plain(obj: Any, where: str = "model") -> Any:
    """JSON-ready copy of ``obj``: numpy scalars/arrays to Python, tuples to lists, keys to str.

    Raises ``ValueError`` naming the offending key path for NaN/inf (strict JSON) or
    unsupported types.
    """
    if isinstance(obj, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist(), where)
    if isinstance(obj, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        if not math.isfinite(f):
            raise ValueError(f"{where}: {f} is not valid in a model artefact (strict JSON has "
                             "no NaN/inf); use null for an undefined value")
        return f
    if obj is None or isinstance(obj, str):
        return obj
    raise ValueError(f"{where}: cannot store {type(obj).__name__} {obj!r} in a model artefact")


def canonical_json(obj: Any) -> str:
    """Canonical JSON text: sorted keys, no whitespace, UTF-8, strict (no NaN)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)


def content_hash(content: Mapping[str, Any]) -> str:
    """sha256 (hex) of the canonical JSON of the content keys of an artefact."""
    return hashlib.sha256(
        canonical_json({k: content.get(k) for k in CONTENT_KEYS}).encode()).hexdigest()


def _content(machine_id: str, method: str, model: Mapping, run_ids: Iterable[str],
             n_runs: int | None, noise_um: float | None, stats: Mapping,
             effects: Sequence, parent_version: int | None) -> dict[str, Any]:
    check_id("machine_id", machine_id)
    if not isinstance(method, str) or not method:
        raise ValueError(f"method must be a non-empty string, got {method!r}")
    if not isinstance(model, Mapping):
        raise TypeError(f"model must be a dict (e.g. MachineFit.to_dict()), got "
                        f"{type(model).__name__}")
    ids = sorted({check_id("run_id", str(r)) for r in run_ids})
    if n_runs is None:
        n_runs = len(ids)
    elif ids and int(n_runs) != len(ids):
        raise ValueError(f"n_runs={n_runs} but {len(ids)} distinct run_ids were given")
    if parent_version is not None and int(parent_version) < 1:
        raise ValueError(f"parent_version must be >= 1, got {parent_version!r}")
    return _plain({
        "machine_id": machine_id,
        "method": method,
        "model": model,
        "run_ids": ids,
        "n_runs": int(n_runs),
        "noise_um": None if noise_um is None else float(noise_um),
        "stats": dict(stats),
        "effects": list(effects),
        "parent_version": None if parent_version is None else int(parent_version),
    })


def register_model(layout: Layout, machine_id: str, method: str, model: Mapping, *,
                   run_ids: Iterable[str], noise_um: float | None, stats: Mapping,
                   parent_version: int | None = None, effects: Sequence = (),
                   n_runs: int | None = None,
                   timeout_s: float = db.DEFAULT_TIMEOUT_S) -> int:
    """Register a model version; return its number (see module docstring for idempotency)."""
    content = _content(machine_id, method, model, run_ids, n_runs, noise_um, stats, effects,
                       parent_version)
    digest = content_hash(content)
    with db.writer_lock(layout, timeout_s):
        with db.connect(layout, timeout_s=timeout_s) as con:
            from .ingest import recover

            recover(layout, con)
            latest = con.execute(
                "SELECT version, content_hash FROM catalog_models WHERE machine_id = ? "
                "ORDER BY version DESC LIMIT 1", [machine_id]).fetchone()
            if latest is not None and latest[1] == digest:
                return int(latest[0])
            if parent_version is not None:
                ok = con.execute("SELECT 1 FROM catalog_models WHERE machine_id = ? AND "
                                 "version = ?", [machine_id, int(parent_version)]).fetchone()
                if ok is None:
                    raise UnknownModelError(
                        f"parent_version {parent_version} of machine {machine_id!r} is not "
                        "registered")
            version = 1 if latest is None else int(latest[0]) + 1
            created = _dt.datetime.now(_dt.timezone.utc)
            rel = layout.model_file_rel(machine_id, version)
            artefact = {"format": ARTIFACT_FORMAT, "version": version,
                        "created_at": created.isoformat(), "content_hash": digest, **content}
            write_atomic_bytes(layout.abs(rel),
                               (json.dumps(artefact, sort_keys=True, indent=1,
                                           ensure_ascii=False, allow_nan=False) + "\n").encode())
            _before_model_commit(layout, machine_id, version)
            with db.transaction(con):
                con.execute(
                    "INSERT INTO catalog_models (machine_id, version, method, created_at, n_runs, "
                    "noise_um, content_hash, parent_version, stats, effects, run_ids, "
                    "artifact_rel) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    [machine_id, version, content["method"], created, content["n_runs"],
                     content["noise_um"], digest, content["parent_version"],
                     canonical_json(content["stats"]), canonical_json(content["effects"]),
                     canonical_json(content["run_ids"]), rel])
            return version


def _catalog_rows(con, machine_id: str | None) -> list[dict]:
    sql = ("SELECT machine_id, version, method, created_at, n_runs, noise_um, content_hash, "
           "parent_version, stats, effects, run_ids, artifact_rel FROM catalog_models")
    params: list = []
    if machine_id is not None:
        sql += " WHERE machine_id = ?"
        params.append(machine_id)
    cur = con.execute(sql + " ORDER BY machine_id, version", params)
    names = [d[0] for d in cur.description]
    rows = [dict(zip(names, r)) for r in cur.fetchall()]
    for row in rows:
        for k in ("stats", "effects", "run_ids"):
            row[k] = json.loads(row[k]) if row[k] is not None else None
    return rows


def model_versions(layout: Layout, machine_id: str | None = None, *,
                   timeout_s: float = db.DEFAULT_TIMEOUT_S) -> list[dict]:
    """Catalog rows (dicts) of registered models, by machine then version."""
    with db.connect(layout, read_only=True, timeout_s=timeout_s) as con:
        rows = _catalog_rows(con, machine_id)
    for row in rows:
        row["artifact_path"] = str(layout.abs(row.pop("artifact_rel")))
    return rows


def load_model(layout: Layout, machine_id: str, version: int | None = None, *,
               timeout_s: float = db.DEFAULT_TIMEOUT_S) -> dict:
    """The artefact dict of ``version`` (latest when None), hash-verified.

    Keys: ``format, version, created_at, content_hash`` and the content keys
    (``machine_id, method, model, run_ids, n_runs, noise_um, stats, effects, parent_version``).
    """
    with db.connect(layout, read_only=True, timeout_s=timeout_s) as con:
        rows = _catalog_rows(con, machine_id)
    if not rows:
        raise UnknownModelError(f"no model registered for machine {machine_id!r}")
    if version is None:
        row = rows[-1]
    else:
        match = [r for r in rows if r["version"] == int(version)]
        if not match:
            raise UnknownModelError(
                f"machine {machine_id!r} has no model version {version}; registered: "
                f"{', '.join(str(r['version']) for r in rows)}")
        row = match[0]
    path = layout.abs(row["artifact_rel"])
    try:
        artefact = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ModelIntegrityError(f"model artefact {path} (machine {machine_id!r} version "
                                  f"{row['version']}) is missing") from exc
    except json.JSONDecodeError as exc:
        raise ModelIntegrityError(f"model artefact {path} is not valid JSON: {exc}") from exc
    actual = content_hash(artefact)
    if actual != row["content_hash"] or artefact.get("version") != row["version"]:
        raise ModelIntegrityError(
            f"model artefact {path} (machine {machine_id!r} version {row['version']}) does not "
            f"match its registered content hash {row['content_hash'][:12]}... (now "
            f"{actual[:12]}...): the file was modified after registration")
    return artefact
