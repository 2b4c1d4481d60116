"""The analysis worker: windows, leases, the pipeline, results, rules and alerts."""
