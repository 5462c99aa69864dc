"""gcs: the operator's ground station: planning, dry runs, the fleet daemon, log review."""
