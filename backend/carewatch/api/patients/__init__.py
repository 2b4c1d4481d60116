"""Patients: list with live status, create/update/archive, relatives, per-patient settings."""
