"""Subscription secrets, stored encrypted with AES-256-GCM: a webhook's signing secret (generated as
``whsec_`` + base64 of 24 random bytes, shown once), a channel's whole Apprise URL (its credentials) and
the key of an e-mail subscription's link tokens (:mod:`carewatch.webhooks.tokens`).

The secret must be available in plaintext to sign every delivery, so a
hash (as for API keys) cannot work.  The encryption key is derived from the
server secret (``CAREWATCH_SECRET_KEY`` or the generated ``secret_key``
file, see ``carewatch.settings``) with HMAC-SHA256 and a fixed label, so a
copy of the database alone does not reveal the secrets; rotating the server
secret makes existing subscriptions undecryptable (re-create them).
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os

from cryptography.hazmat.primitives.ciphers.aead import AESGCM

PREFIX = "whsec_"
SECRET_BYTES = 24
_LABEL = b"carewatch webhook secrets v1"
SIGNING_SECRET = b"webhook-subscription-secret"
"""Associated data of a signing secret: a ciphertext decrypts only as what it was encrypted as."""
CHANNEL_URL = b"notification-channel-url"
EMAIL_LINK_KEY = b"email-subscription-link-key"


def new_secret() -> str:
    """A fresh ``whsec_…`` secret."""
    return PREFIX + base64.b64encode(os.urandom(SECRET_BYTES)).decode()


def _key(pepper: bytes) -> bytes:
    return hmac.new(pepper, _LABEL, hashlib.sha256).digest()


def encrypt(pepper: bytes, secret: str, purpose: bytes = SIGNING_SECRET) -> tuple[bytes, bytes]:
    """``(nonce, ciphertext)`` of ``secret`` under the key derived from ``pepper``."""
    nonce = os.urandom(12)
    return nonce, AESGCM(_key(pepper)).encrypt(nonce, secret.encode(), purpose)


def decrypt(pepper: bytes, nonce: bytes, ciphertext: bytes, purpose: bytes = SIGNING_SECRET) -> str:
    """The plaintext secret; raises ``cryptography.exceptions.InvalidTag`` under a wrong key or purpose."""
    return AESGCM(_key(pepper)).decrypt(nonce, ciphertext, purpose).decode()
