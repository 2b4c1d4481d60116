"""Accounts and sessions: login (cookie or bearer token), logout, password change, CSRF."""
