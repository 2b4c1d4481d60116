"""Which webhook URLs may be called: http(s) to public addresses only, unless allowed.

Private, loopback, link-local, multicast, reserved and unspecified
addresses are refused (a webhook must not become a way to reach the care
home's internal network); every address a host name resolves to is checked,
at subscription time and again before each attempt.
"""

from __future__ import annotations

import ipaddress
import socket
from urllib.parse import urlsplit

from carewatch.errors import InputError


def _is_public(address: str) -> bool:
    ip = ipaddress.ip_address(address.split("%", 1)[0])
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped:
        ip = ip.ipv4_mapped
    return not (ip.is_private or ip.is_loopback or ip.is_link_local or ip.is_multicast or ip.is_reserved
                or ip.is_unspecified)


def check_target(url: str, *, allow_private: bool) -> None:
    """Raise InputError unless ``url`` is an acceptable webhook target."""
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise InputError("webhook URL must be http:// or https:// with a host", field="url")
    if allow_private:
        return
    try:
        infos = socket.getaddrinfo(parts.hostname, parts.port or (443 if parts.scheme == "https" else 80),
                                   type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise InputError(f"cannot resolve {parts.hostname}: {exc}", field="url") from None
    for info in infos:
        if not _is_public(info[4][0]):
            raise InputError(f"{parts.hostname} resolves to a private or loopback address ({info[4][0]})",
                             field="url")
