"""Executors: how cases run on this machine (``local``) or a cluster (``slurm``)."""
