# Dagster instance of Truerail. `truerail` copies this file to $TRUERAIL_HOME/dagster/ and points
# DAGSTER_HOME there, so runs, events and schedules live beside the warehouse they describe:
# with no storage section, Dagster keeps them in local SQLite files under DAGSTER_HOME (nothing to
# install, nothing to configure).

# DuckDB admits one writer process at a time: runs that write the warehouse carry the tag
# truerail/warehouse-writer and are queued one at a time (the warehouse also takes a file lock).
run_coordinator:
  module: dagster._core.run_coordinator
  class: QueuedRunCoordinator
  config:
    max_concurrent_runs: 4
    tag_concurrency_limits:
      - key: truerail/warehouse-writer
        limit: 1

telemetry:
  enabled: false
