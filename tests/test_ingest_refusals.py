"""Every hand-written bad file is refused by the warehouse with its reason (the exact row and
column of each rule are asserted in test_schemas.py), kept in the quarantine, and leaves the
stored data byte-for-byte unchanged."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from warehouse import Warehouse

BAD = Path(__file__).parent / "data" / "bad"
GOOD = Path(__file__).parent / "data" / "good"


def _tree_digest(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _snapshot(wh: Warehouse):
    """The stored data: Parquet files byte for byte, and the views' full contents."""
    points = wh.sql("SELECT * FROM points ORDER BY machine_id, run_id, travel, measured_at")
    runs = wh.sql("SELECT * FROM runs ORDER BY machine_id, run_id")
    return _tree_digest(wh.layout.points_dir), points, runs


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    home = tmp_path_factory.mktemp("home")
    wh = Warehouse(home)
    report = wh.ingest([GOOD / "two_runs.csv"])
    assert [f.status for f in report.files] == ["landed"]
    return wh


@pytest.mark.parametrize("bad", sorted(BAD.glob("*.csv")), ids=lambda p: p.stem)
def test_bad_file_is_refused_and_changes_nothing(loaded, bad):
    wh = loaded
    before = _snapshot(wh)
    n_rejections = wh.sql("SELECT count(*) FROM rejections")[1][0][0]
    report = wh.ingest([bad])
    (outcome,) = report.files
    assert outcome.status == "refused"
    assert bad.name in outcome.reason
    assert outcome.n_runs_new == 0 and outcome.n_points_new == 0
    assert _snapshot(wh) == before
    # The refusal is kept: a row in the rejections view and a copy with its reason.
    _, rows = wh.sql("SELECT path, reason FROM rejections WHERE path = ?", [str(bad)])
    assert rows and rows[-1][1] == outcome.reason
    assert wh.sql("SELECT count(*) FROM rejections")[1][0][0] >= n_rejections
    kept = [p for p in wh.layout.rejected_dir.iterdir() if p.name.endswith(bad.name)]
    assert kept and kept[0].read_bytes() == bad.read_bytes()
    assert outcome.reason in (kept[0].parent / (kept[0].name + ".reason.txt")).read_text()
