"""What a viewer reads of a delivery attempt.

Admins read it whole.  Anyone else — a nurse, the relative who owns the subscription — reads whether
delivery works (status, latency, error) but not what some server answered (``response_head``: a
webhook must not be a way to read a server's answers), and the error without any IP address that
their subscription's URL does not name: a library's message may name the address a name resolved to,
a proxy or the site's mail relay, none of which a relative gave.
"""

from __future__ import annotations

import ipaddress
import re

from carewatch.accounts.enums import Role
from carewatch.accounts.service import Principal
from carewatch.webhooks.schemas import AttemptOut

HIDDEN = "[address]"
_IPV4 = re.compile(r"(?<![\w.])\d{1,3}(?:\.\d{1,3}){3}(?![\w.])")
_IPV6 = re.compile(r"(?<![\w:])[0-9A-Fa-f]{0,4}(?::[0-9A-Fa-f]{0,4}){2,7}(?:%\w+)?(?![\w:])")


def _is_address(text: str) -> bool:
    try:
        ipaddress.ip_address(text.split("%", 1)[0])
    except ValueError:
        return False
    return True


def without_addresses(text: str, *, url: str) -> str:
    """``text`` with every IP address that ``url`` does not contain replaced by ``[address]``."""

    def hide(match: re.Match[str]) -> str:
        found = match.group(0)
        return HIDDEN if _is_address(found) and found.lower() not in url.lower() else found

    return _IPV6.sub(hide, _IPV4.sub(hide, text))


def attempt_seen_by(viewer: Principal, attempt: AttemptOut, *, url: str) -> AttemptOut:
    if viewer.role == Role.ADMIN:
        return attempt
    error = None if attempt.error is None else without_addresses(attempt.error, url=url)
    return attempt.model_copy(update={"response_head": None, "error": error})
