"""Second probe, finding 3, against a real uvicorn: the IPv6 forms that carry an IPv4 address do not let a
subscription reach a private one.

Python's ``is_global`` says True for the IPv4-compatible (``::/96``) and IPv4-translated
(``::ffff:0:0:0/96``) forms and for local-use NAT64 (``64:ff9b:1::/48``): those ranges are refused
outright (none is routed on the internet).  The well-known NAT64 prefix, 6to4 and Teredo are unwrapped
and their IPv4 address checked, so a public one embedded there is still a target.
"""

from __future__ import annotations

import pytest

from tests.support.api import assert_problem

REFUSED = [
    # the probe's four, accepted with 201 before
    "http://[::7f00:1]/",
    "http://[::a00:1]/",
    "http://[::ffff:0:7f00:1]/",
    "http://[64:ff9b:1::7f00:1]/",
    # the same ranges with a public IPv4 address (93.184.216.34) inside: not the internet either
    "http://[::5db8:d822]/hook",
    "http://[::ffff:0:5db8:d822]/hook",
    "http://[64:ff9b:1:5db8:d8:2200::]/hook",
    "http://[64:ff9b:1::5db8:d822]/hook",
    # unwrapped since the first round: well-known NAT64, 6to4, Teredo (server 65.54.227.120, client 192.168.0.45)
    "http://[64:ff9b::7f00:1]/",
    "http://[64:ff9b::c0a8:1]:8080/",
    "http://[2002:a00:1::1]/",
    "http://[2002:c0a8:1::]/",
    "http://[2001:0:4136:e378:8000:63bf:3f57:ffd2]/",
    "http://[::ffff:169.254.169.254]/latest/meta-data",
]
ACCEPTED = [
    "http://[2606:4700:4700::1111]/hook",
    "http://[64:ff9b::5db8:d822]/hook",  # NAT64 of a public address
    "http://[2002:5db8:d822::1]/hook",  # 6to4 of a public address
]


def _subscribe(site, url: str):
    return site.http.post(f"/api/v1/patients/{site.p1}/webhooks", headers=site.h["rel1"], json={"url": url})


def test_ipv6_forms_of_private_addresses_are_refused(site):
    accepted = []
    for url in REFUSED:
        r = _subscribe(site, url)
        if r.status_code != 422:
            accepted.append((url, r.status_code))
            continue
        body = assert_problem(r, 422)
        assert body["errors"][0]["loc"][-1] == "url", body
    assert accepted == []
    assert site.http.get("/api/v1/webhooks", headers=site.h["rel1"]).json() == []


@pytest.mark.parametrize("url", ACCEPTED)
def test_public_addresses_in_the_same_forms_stay_targets(site, url):
    r = _subscribe(site, url)
    assert r.status_code == 201, r.text


@pytest.mark.parametrize("server", ["[::7f00:1]", "[::ffff:0:a00:1]", "[64:ff9b:1::a00:1]"])
def test_a_channel_server_in_those_forms_is_refused(site, server):
    assert_problem(_subscribe(site, f"ntfy://{server}/alerts"), 422)


def test_a_channel_server_given_as_a_public_ipv6_address_is_a_target(site):
    r = _subscribe(site, "ntfy://[2606:4700:4700::1111]/alerts")
    assert r.status_code == 201, r.text
