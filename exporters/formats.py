"""Writers of compensation tables, one function per controller format (text in, no I/O).

Each writer takes the tables and a header dict and returns ``{file name: text}``; the service
writes them atomically. A new format is one function and one line in :data:`FORMATS`.
"""

from __future__ import annotations

import json
from collections.abc import Callable

from exporters.tables import Table

#: Sinumerik machine-axis names of the linear axes (the usual 1:1 configuration AX1..AX3).
SINUMERIK_AXIS = {"X": "AX1", "Y": "AX2", "Z": "AX3"}


def _file_stem(header: dict) -> str:
    return f"{header['machine_id']}_v{header['version']:04d}"


def write_csv(tables: list[Table], header: dict) -> dict[str, str]:
    """One CSV per table: ``position_mm,error_um,correction_um`` (generic; any controller)."""
    files = {}
    for t in tables:
        lines = [f"# {header['machine_id']} model v{header['version']} ({header['content_hash'][:12]}): "
                 f"correction on {t.output_axis} vs {t.input_axis}, pitch {t.pitch_mm:g} mm; correction = -error",
                 f"{t.input_axis.lower()}_mm,error_um,correction_um"]
        lines += [f"{p:.4f},{-c:.4f},{c:.4f}" for p, c in zip(t.positions_mm, t.correction_um)]
        files[f"{_file_stem(header)}_{t.input_axis}to{t.output_axis}.csv"] = "\n".join(lines) + "\n"
    return files


def write_json(tables: list[Table], header: dict) -> dict[str, str]:
    """All tables in one JSON document (for the plant's own compensation system)."""
    doc = {
        **header,
        "tables": [
            {
                "input_axis": t.input_axis,
                "output_axis": t.output_axis,
                "start_mm": t.start_mm,
                "pitch_mm": t.pitch_mm,
                "correction_um": [round(float(c), 4) for c in t.correction_um],
            }
            for t in tables
        ],
    }
    return {f"{_file_stem(header)}.json": json.dumps(doc, indent=2, sort_keys=True) + "\n"}


def write_sinumerik_cec(tables: list[Table], header: dict) -> dict[str, str]:
    """Siemens Sinumerik cross-error compensation (CEC) tables as an NC program.

    Values in mm (``$AN_CEC`` system variables); the tables still need MD18342
    ``$MN_MM_CEC_MAX_POINTS`` >= their length and ``$MA_CEC_ENABLE`` on the output axes.
    """
    lines = [
        f"; Truerail compensation: machine {header['machine_id']}, model v{header['version']} "
        f"({header['method']}, {header['content_hash'][:12]})",
        "; correction = -predicted error; reference state 20 degC, no load",
        "%_N_NC_CEC_INI",
        "CHANDATA(1)",
    ]
    for k, t in enumerate(tables):
        lines += [f"$AN_CEC[{k},{i}]={c / 1000.0:.6f}" for i, c in enumerate(t.correction_um)]
        lines += [
            f"$AN_CEC_INPUT_AXIS[{k}]={SINUMERIK_AXIS[t.input_axis]}",
            f"$AN_CEC_OUTPUT_AXIS[{k}]={SINUMERIK_AXIS[t.output_axis]}",
            f"$AN_CEC_STEP[{k}]={t.pitch_mm:.4f}",
            f"$AN_CEC_MIN[{k}]={t.start_mm:.4f}",
            f"$AN_CEC_MAX[{k}]={t.end_mm:.4f}",
            f"$AN_CEC_DIRECTION[{k}]=0",
            f"$AN_CEC_MULT_BY_TABLE[{k}]=0",
            f"$AN_CEC_IS_MODULO[{k}]=0",
        ]
    lines.append("M17")
    return {f"{_file_stem(header)}_NC_CEC.INI": "\n".join(lines) + "\n"}


FORMATS: dict[str, Callable[[list[Table], dict], dict[str, str]]] = {
    "csv": write_csv,
    "json": write_json,
    "sinumerik-cec": write_sinumerik_cec,
}
