"""Fleets: fleet files, the batch runner, the schedule and conflicts in time, and the jobs workers run."""
