"""Partitioning shared by every per-machine asset."""

import dagster as dg

#: One partition per machine, keyed by the v1 ``machine_id``. Keys are added by the landing
#: sensor (and by ``truerail demo``) the first time a machine's data arrives.
machines = dg.DynamicPartitionsDefinition(name="machine")
