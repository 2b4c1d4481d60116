"""Alerts: list and filter, acknowledge, resolve, snooze, notes, audit trail."""
