"""Webhook subscriptions: create (secret shown once), list, delete, test-send, delivery log."""
