"""Alerts for relatives and admins, and their signed webhook delivery."""
