"""Dagster definitions for Truerail: one folder per domain, thin assets that call library code.

- ``ingest/``   landing folder -> validated measurements per machine (+ blocking GX checks, sensor)
- ``modeling/`` measurements -> registered error model per machine (+ nightly refit)

``pipelines.definitions.defs`` is what ``dagster dev`` / ``dg dev`` load (see ``pyproject.toml``).
"""

import os

# The numerics solve many small systems (tens to a few hundred unknowns): BLAS threads only add
# contention there (measured: 40 ms vs 200-900 ms per machine fit on 2 cores), so pin them to one
# unless the user chose otherwise. Must run before numpy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
