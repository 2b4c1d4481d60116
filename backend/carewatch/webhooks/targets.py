"""Which hosts may be called: webhooks and notification channels reach globally routable addresses only,
unless allowed.

A webhook must not become a way to reach the care home's internal network
or a cloud's metadata service.  So a URL is first normalised (Unicode NFKC,
then IDNA for the host: ``http://９３.１８４.２１６.３４/`` is
``http://93.184.216.34/``), and every address its host resolves to must be
globally routable (:attr:`ipaddress.IPv4Address.is_global`), also after
unwrapping the IPv6 forms that carry an IPv4 address (IPv4-mapped, 6to4,
well-known NAT64, Teredo).  The IPv6 ranges that only ever carry an IPv4
address inside a site — IPv4-compatible ``::/96``, IPv4-translated
``::ffff:0:0:0/96``, local-use NAT64 ``64:ff9b:1::/48`` (whose prefix
length, and so where the IPv4 address sits, is the site's choice) — are
refused whatever they carry: Python's ``is_global`` calls them global.  The
check runs at subscription time, again before each attempt and at every
connection of an attempt (:mod:`carewatch.webhooks.egress`); its messages
never reveal what a name resolved to.
"""

from __future__ import annotations

import ipaddress
import socket
import unicodedata
from urllib.parse import urlsplit, urlunsplit

from carewatch.errors import InputError

SIX_TO_FOUR = ipaddress.ip_network("2002::/16")
NAT64 = ipaddress.ip_network("64:ff9b::/96")
SITE_ONLY = (
    ipaddress.ip_network("::/96"),  # IPv4-compatible (deprecated, RFC 4291)
    ipaddress.ip_network("::ffff:0:0:0/96"),  # IPv4-translated (RFC 2765)
    ipaddress.ip_network("64:ff9b:1::/48"),  # local-use NAT64 (RFC 8215)
)


def _embedded_ipv4(ip: ipaddress.IPv6Address) -> list[ipaddress.IPv4Address]:
    """The IPv4 addresses an IPv6 address stands for (mapped, 6to4, NAT64, Teredo server and client)."""
    found = []
    if ip.ipv4_mapped:
        found.append(ip.ipv4_mapped)
    if ip in SIX_TO_FOUR:
        found.append(ipaddress.IPv4Address(int(ip) >> 80 & 0xFFFFFFFF))
    if ip in NAT64:
        found.append(ipaddress.IPv4Address(int(ip) & 0xFFFFFFFF))
    if ip.teredo:
        found.extend(ip.teredo)
    return found


def is_global_address(address: str) -> bool:
    """Whether ``address`` (and every IPv4 address it embeds) is globally routable."""
    ip = ipaddress.ip_address(address.split("%", 1)[0])
    if isinstance(ip, ipaddress.IPv6Address) and any(ip in net for net in SITE_ONLY):
        return False
    candidates = [ip] + (_embedded_ipv4(ip) if isinstance(ip, ipaddress.IPv6Address) else [])
    return all(candidate.is_global and not candidate.is_multicast for candidate in candidates)


def normalise_url(url: str) -> str:
    """``url`` in NFKC with an IDNA (ASCII) host name; raises InputError when it cannot be."""
    text = unicodedata.normalize("NFKC", url.strip())
    try:
        parts = urlsplit(text)
        host = parts.hostname
        port = parts.port
    except ValueError as exc:
        raise InputError(f"webhook URL is malformed: {exc}", field="url") from None
    if parts.scheme.lower() not in ("http", "https") or not host:
        raise InputError("webhook URL must be http:// or https:// with a host", field="url")
    if any(ord(c) < 0x21 for c in text):
        raise InputError("webhook URL must not contain spaces or control characters", field="url")
    try:
        ascii_host = host if host.isascii() else host.encode("idna").decode("ascii")
    except UnicodeError:
        raise InputError(
            "webhook URL has a host name that is not a valid internationalised name", field="url"
        ) from None
    if ":" in ascii_host:
        ascii_host = f"[{ascii_host}]"
    userinfo = parts.netloc.rpartition("@")[0]
    netloc = (f"{userinfo}@" if userinfo else "") + ascii_host + (f":{port}" if port is not None else "")
    return urlunsplit((parts.scheme.lower(), netloc, parts.path, parts.query, parts.fragment))


def check_target(url: str, *, allow_private: bool) -> str:
    """The normalised ``url``; raises InputError unless it is an acceptable webhook target."""
    url = normalise_url(url)
    parts = urlsplit(url)
    check_host(
        parts.hostname or "", parts.port or (443 if parts.scheme == "https" else 80), allow_private=allow_private
    )
    return url


def check_host(host: str, port: int, *, allow_private: bool) -> None:
    """Raises InputError unless every address ``host`` resolves to is globally routable (or private
    targets are allowed): the check of a webhook's host and of a notification channel's server."""
    if allow_private:
        return
    host = host.removeprefix("[").removesuffix("]")  # an IPv6 literal as some Apprise plugins name it
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError):
        raise InputError(f"cannot resolve {host}", field="url") from None
    # an address is a host string for AF_INET and AF_INET6, the only families a URL host resolves to
    if not infos or not all(isinstance(address := info[4][0], str) and is_global_address(address) for info in infos):
        raise InputError(f"{host} is not a public internet address", field="url")
