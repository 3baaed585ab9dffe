"""Fixtures every test module sees, registered once.

``slurm_cluster`` is session-scoped; imported into two test modules it would be two
fixtures, two sessions' worth of the cluster's lock in one process, and a restart in one
module would wait for ever on the other's shared lock."""

from slurm_fixture import slurm_cluster  # noqa: F401
