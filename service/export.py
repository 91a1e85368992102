"""``truerail export``: compensation tables of a registered model, written atomically."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path


def export_tables(wh, machine_id: str, fmt: str, out_dir: str, *, version: int | None = None,
                  pitch_mm: float | None = None, max_correction_um: float | None = None) -> Path:
    """Write the tables of ``machine_id``'s model (latest or ``version``) in format ``fmt``.

    Everything lands in one new folder ``<out_dir>/<machine>_v<NNNN>_<fmt>/`` (tables and an
    ``export.json`` manifest), renamed into place only when complete; an existing export of the
    same model and format is replaced whole. A table beyond the safe limit refuses the export
    (:class:`exporters.UnsafeTableError`) and nothing is written.

    Returns the folder.
    """
    from exporters import DEFAULT_MAX_CORRECTION_UM, FORMATS, build_tables, term_summaries
    from service.predict import load_spatial_model

    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; available: {', '.join(sorted(FORMATS))}")
    model, record = load_spatial_model(wh, machine_id, version)
    limit = DEFAULT_MAX_CORRECTION_UM if max_correction_um is None else float(max_correction_um)
    tables, check = build_tables(model, pitch_mm=pitch_mm, max_correction_um=limit)
    terms = term_summaries(model)
    header = {
        "machine_id": machine_id,
        "version": int(record["version"]),
        "method": record["method"],
        "content_hash": record["content_hash"],
        "reference_state": {"temperature_c": 20.0, "condition": "no_load", "travel": "mean"},
    }
    files = FORMATS[fmt](tables, header)
    manifest = {
        **header,
        "format": fmt,
        "safe_limit_um": limit,
        **check,
        # the effect terms (truerail diagnose --apply): the tables hold them at the reference
        # state; those whose size depends on the state need the controller's own compensation
        "terms": terms,
        "state_dependent_terms": [t["term"] for t in terms if t["state_dependent"]],
        "tables": [
            {"input_axis": t.input_axis, "output_axis": t.output_axis, "start_mm": t.start_mm,
             "pitch_mm": t.pitch_mm, "n_points": int(t.correction_um.size)}
            for t in tables
        ],
        "files": sorted(files),
    }
    files["export.json"] = json.dumps(manifest, indent=2, sort_keys=True) + "\n"

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{machine_id}_v{header['version']:04d}_{fmt}"
    staging = Path(tempfile.mkdtemp(dir=out, prefix=f".{target.name}."))
    try:
        for name, text in files.items():
            (staging / name).write_text(text)
        if target.exists():
            old = Path(tempfile.mkdtemp(dir=out, prefix=f".{target.name}.old."))
            os.replace(target, old / "previous")
            os.replace(staging, target)
            shutil.rmtree(old)
        else:
            os.replace(staging, target)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return target
