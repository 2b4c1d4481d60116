"""Signed tokens of the links in e-mails: confirm an address, unsubscribe it; both work without a login.

A token is ``<subscription id>.<purpose>.<expiry, epoch s; 0: never>.<MAC>``, the MAC an HMAC-SHA256
under the subscription's own link key (random, stored encrypted like a webhook's secret) of the purpose,
the subscription, its address, the expiry and, for a confirmation, when that confirmation e-mail was sent.
So a deleted subscription's links never work again (even under a reused id), and a newer confirmation
e-mail, or an unsubscription, makes the older confirmation links void.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
from dataclasses import dataclass
from datetime import UTC, datetime

from carewatch.webhooks.enums import TokenPurpose

KEY_BYTES = 32
MAX_TOKEN = 200


def new_key() -> str:
    return base64.urlsafe_b64encode(os.urandom(KEY_BYTES)).decode()


@dataclass(frozen=True)
class Token:
    subscription_id: int
    purpose: TokenPurpose
    expires_at: datetime | None
    mac: str


def _mac(
    key: str, purpose: TokenPurpose, subscription_id: int, address: str, expires: int, sent_at: datetime | None
) -> str:
    sent = "" if sent_at is None else str(int(sent_at.timestamp() * 1e6))
    text = f"{purpose}:{subscription_id}:{address}:{expires}:{sent}".encode()
    digest = hmac.new(base64.urlsafe_b64decode(key), text, hashlib.sha256).digest()
    return base64.urlsafe_b64encode(digest).decode().rstrip("=")


def make(
    key: str,
    purpose: TokenPurpose,
    *,
    subscription_id: int,
    address: str,
    expires_at: datetime | None = None,
    sent_at: datetime | None = None,
) -> str:
    expires = 0 if expires_at is None else int(expires_at.timestamp())
    return f"{subscription_id}.{purpose}.{expires}.{_mac(key, purpose, subscription_id, address, expires, sent_at)}"


def parse(text: str) -> Token | None:
    """The parts of a token, unchecked; None for one that cannot be a token."""
    parts = text.strip().split(".")
    if len(text) > MAX_TOKEN or len(parts) != 4 or not parts[0].isdigit() or not parts[2].isdigit():
        return None
    if int(parts[0]) >= 2**31:  # no such id: the column is a 32-bit integer
        return None
    try:
        purpose = TokenPurpose(parts[1])
    except ValueError:
        return None
    expires = int(parts[2])
    return Token(int(parts[0]), purpose, None if expires == 0 else datetime.fromtimestamp(expires, UTC), parts[3])


def valid(key: str, token: Token, *, address: str, sent_at: datetime | None = None) -> bool:
    """Whether ``token``'s MAC is the subscription's (its expiry is the caller's to judge)."""
    expires = 0 if token.expires_at is None else int(token.expires_at.timestamp())
    expected = _mac(key, token.purpose, token.subscription_id, address, expires, sent_at)
    return hmac.compare_digest(expected, token.mac)
