"""The suite's fixtures live in ``tests/support/fixtures.py``; helpers in ``tests/support/``."""

import os

# Argon2 at its cheapest for every process of the suite (servers and gateways started by tests inherit it):
# at the default cost, logins were the suite's largest expense.  tests/accounts checks the default cost.
os.environ.setdefault("CAREWATCH_AUTH_PASSWORD_HASH_TIME_COST", "1")
os.environ.setdefault("CAREWATCH_AUTH_PASSWORD_HASH_MEMORY_KIB", "32")

pytest_plugins = ("tests.support.fixtures",)
