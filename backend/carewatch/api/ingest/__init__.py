"""Ingest over HTTP: frame batches from remote gateways."""
