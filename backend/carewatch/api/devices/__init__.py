"""Devices (boards): registration, assignments to patients over time, gaps and counters, API keys."""
