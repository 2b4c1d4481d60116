"""Issue 12, items 5, 6 and 12: login throttling without lockouts, proxies, the password-change
throttle, password strength and case-insensitive usernames — against a real uvicorn.

Delays are made short through the settings (a second or two) and pass on a fake
clock (``clock.advance``), not in real time: a loaded machine that takes a
second per Argon2 check must not let a delay expire between two requests.
Assertions are on status codes and ``Retry-After`` values.
Client addresses other than 127.0.0.1 are other loopback addresses (the
client socket is bound to 127.0.0.2 …, which Linux routes to the server on
127.0.0.1).
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import uuid
from contextlib import contextmanager

import httpx
import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.exc import IntegrityError

from carewatch.accounts import repository as accounts_repo
from carewatch.bench.net import free_port
from carewatch.store import migrate
from carewatch.store.db import Database, create_postgres_database, drop_postgres_database
from tests.support.api import PASSWORD, make_user, wait_until_serving

PG_ADMIN_DSN = os.environ.get(
    "CAREWATCH_TEST_PG", "postgresql://postgres@127.0.0.1:5432/postgres"
)  # as tests/conftest.py
PROBLEM = "application/problem+json"
pytestmark = pytest.mark.usefixtures("login_clock")  # every throttle delay here waits for the fake clock


@contextmanager
def client_at(site, address: str, **kw):
    """An httpx client whose connections come from ``address`` (a loopback address)."""
    transport = httpx.HTTPTransport(local_address=address)
    with httpx.Client(base_url=site.url, transport=transport, timeout=30, **kw) as c:
        yield c


def login(http, username: str, password: str, headers: dict | None = None) -> httpx.Response:
    return http.post("/api/v1/auth/token", json={"username": username, "password": password}, headers=headers)


def retry_after(r: httpx.Response) -> int:
    assert r.status_code == 429, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    value = int(r.headers["retry-after"])
    assert value >= 1
    return value


def fast_throttle(monkeypatch, **values) -> None:
    """Small numbers for the throttle (CAREWATCH_AUTH_*), set before the server starts."""
    defaults = {"THROTTLE_FREE_FAILURES": 2, "THROTTLE_BASE_DELAY_S": 1, "THROTTLE_MAX_DELAY_S": 4}
    for name, value in {**defaults, **values}.items():
        monkeypatch.setenv(f"CAREWATCH_AUTH_{name}", str(value))


def site_with(request, monkeypatch, **values):
    """The ``site`` fixture, started after the throttle settings are in the environment."""
    fast_throttle(monkeypatch, **values)
    return request.getfixturevalue("site")


# --- item 5: no lockout of the staff; delays per (account, address) ----------------------------


def test_wrong_passwords_from_one_address_do_not_lock_the_admin_out(site, password, caplog):
    """The probe: five wrong passwords locked the admin for 15 minutes. Defaults: only the guesser waits."""
    caplog.set_level(logging.WARNING, logger="carewatch.auth")
    with client_at(site, "127.0.0.2") as attacker:
        codes = [login(attacker, "admin", f"guess-{i}").status_code for i in range(8)]
        assert codes[:3] == [401] * 3 and set(codes[3:]) == {429}  # 3 free failures, then delays
        r = login(attacker, "admin", password)  # the right password from the guesser's address waits too
        assert 1 <= retry_after(r) <= 300
    r = login(site.http, "admin", password)  # the admin at their own desk
    assert r.status_code == 200, r.text
    throttled = [rec for rec in caplog.records if rec.name == "carewatch.auth" and "throttled" in rec.getMessage()]
    assert throttled and all("'admin'" in rec.getMessage() and "127.0.0.2" in rec.getMessage() for rec in throttled)
    assert all(rec.levelno == logging.WARNING for rec in throttled)


def test_pair_delay_grows_is_capped_and_passes(database_url, request, password, monkeypatch, login_clock):
    site = site_with(request, monkeypatch, THROTTLE_MAX_DELAY_S=2)
    with client_at(site, "127.0.0.3") as c:
        assert [login(c, "nurse", "wrong").status_code for _ in range(2)] == [401, 401]
        first = retry_after(login(c, "nurse", "wrong"))  # refused: not even checked, not counted
        assert first == 1
        assert retry_after(login(c, "nurse", password)) == 1  # right password: 429 until the delay passed
        login_clock.advance(first + 0.1)
        assert login(c, "nurse", "wrong").status_code == 401  # third failure
        second = retry_after(login(c, "nurse", "wrong"))
        assert second == 2  # doubled
        login_clock.advance(second + 0.1)
        assert login(c, "nurse", "wrong").status_code == 401
        assert retry_after(login(c, "nurse", "wrong")) == 2  # the cap (THROTTLE_MAX_DELAY_S), not 4
        # the same account from another address is not delayed by this pair
        with client_at(site, "127.0.0.4") as other:
            assert login(other, "nurse", password).status_code == 200
        login_clock.advance(2.1)
        assert login(c, "nurse", password).status_code == 200  # once the delay passed, the right password works
        # a success starts the pair afresh
        assert [login(c, "nurse", "wrong").status_code for _ in range(2)] == [401, 401]


def test_account_cap_over_all_addresses_slows_new_addresses_only(
    database_url, request, password, monkeypatch, login_clock
):
    site = site_with(request, monkeypatch, THROTTLE_FREE_FAILURES=100, MAX_FAILURES_PER_ACCOUNT=4, ACCOUNT_DELAY_S=1)
    assert login(site.http, "rel1", password).status_code == 200  # 127.0.0.1 is an address rel1 uses
    for i in range(4):  # a distributed guesser: one failure from each address
        with client_at(site, f"127.0.1.{i + 1}") as bot:
            assert login(bot, "rel1", "guess").status_code == 401
    with client_at(site, "127.0.2.1") as new:
        r = login(new, "rel1", password)
        assert retry_after(r) == 1  # slowed by ACCOUNT_DELAY_S, not locked
        login_clock.advance(1.1)
        assert login(new, "rel1", password).status_code == 200
    assert login(site.http, "rel1", password).status_code == 200  # a known address is not slowed at all


def test_address_spraying_many_accounts_is_delayed(database_url, request, password, monkeypatch):
    site = site_with(request, monkeypatch, THROTTLE_FREE_FAILURES=100, MAX_FAILURES_PER_ADDRESS=3)
    with client_at(site, "127.0.3.1") as sprayer:
        for name in ("admin", "nurse", "rel1"):
            assert login(sprayer, name, "Summer2026!").status_code == 401
        assert retry_after(login(sprayer, "rel2", "Summer2026!")) == 1
        assert retry_after(login(sprayer, "nobody-at-all", "Summer2026!")) == 1  # unknown names alike
    assert login(site.http, "rel2", password).status_code == 200  # other addresses are not affected


def test_forwarded_for_does_not_pick_the_address_without_a_configured_proxy(site, password, monkeypatch):
    """A client on 127.0.0.1 sending X-Forwarded-For stays throttled under 127.0.0.1 (the peer)."""
    fast_throttle(monkeypatch, THROTTLE_FREE_FAILURES=2, THROTTLE_BASE_DELAY_S=30, THROTTLE_MAX_DELAY_S=30)
    monkeypatch.delenv("CAREWATCH_TRUSTED_PROXIES", raising=False)
    server = _serve_like_carewatch(monkeypatch)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as c:
            assert [login(c, "admin", "wrong").status_code for _ in range(2)] == [401, 401]
            assert retry_after(login(c, "admin", password)) > 1
            for spoof in ("1.2.3.4", "1.2.3.4, 127.0.0.1", "10.9.8.7"):
                r = login(c, "admin", password, headers={"X-Forwarded-For": spoof})
                assert retry_after(r) > 1, spoof
    finally:
        server.stop()


def test_forwarded_for_is_read_from_a_configured_proxy_only(site, password, monkeypatch):
    fast_throttle(monkeypatch, THROTTLE_FREE_FAILURES=2, THROTTLE_BASE_DELAY_S=30, THROTTLE_MAX_DELAY_S=30)
    monkeypatch.setenv("CAREWATCH_TRUSTED_PROXIES", "127.0.0.1, 127.0.5.0/24")
    server = _serve_like_carewatch(monkeypatch)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as proxy:
            xff = {"X-Forwarded-For": "203.0.113.9"}
            assert [login(proxy, "nurse", "wrong", xff).status_code for _ in range(2)] == [401, 401]
            assert retry_after(login(proxy, "nurse", password, xff)) > 1  # the client behind the proxy waits
            other = {"X-Forwarded-For": "203.0.113.10"}
            assert login(proxy, "nurse", password, other).status_code == 200  # another client behind it does not
        with httpx.Client(
            base_url=server.url, timeout=30, transport=httpx.HTTPTransport(local_address="127.0.5.7")
        ) as second_proxy:  # a CIDR
            assert retry_after(login(second_proxy, "nurse", password, xff)) > 1
        with httpx.Client(
            base_url=server.url, timeout=30, transport=httpx.HTTPTransport(local_address="127.0.0.9")
        ) as direct:  # not a proxy
            for _ in range(2):
                assert login(direct, "rel1", "wrong", other).status_code == 401
            # its X-Forwarded-For is ignored: throttled as 127.0.0.9, whatever it claims
            assert retry_after(login(direct, "rel1", password, {"X-Forwarded-For": "198.51.100.1"})) > 1
    finally:
        server.stop()


def test_carewatch_serve_ignores_forwarded_for_by_default(env_database, tmp_path, monkeypatch):
    """The real launcher: ``carewatch serve`` with no CAREWATCH_TRUSTED_PROXIES reads no proxy header."""
    if not env_database.startswith("sqlite"):
        pytest.skip("the launcher's options do not depend on the database (subprocess start-up)")
    db = Database(env_database)
    make_user(db, "root", "admin")
    db.dispose()
    port = free_port()
    env = {
        **os.environ,
        "DATABASE_URL": env_database,
        "CAREWATCH_DATA_DIR": str(tmp_path / "data"),
        "CAREWATCH_SECRET_KEY": "test-pepper",
        "CAREWATCH_AUTH_THROTTLE_FREE_FAILURES": "1",
        "CAREWATCH_AUTH_THROTTLE_BASE_DELAY_S": "60",
    }
    env.pop("CAREWATCH_TRUSTED_PROXIES", None)
    env.pop("FORWARDED_ALLOW_IPS", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "carewatch", "serve", "--port", str(port), "--log-level", "warning"], env=env
    )
    try:
        base = f"http://127.0.0.1:{port}"
        wait_until_serving(base, proc)
        with httpx.Client(base_url=base, timeout=30) as c:
            assert login(c, "root", "wrong").status_code == 401
            assert retry_after(login(c, "root", PASSWORD, {"X-Forwarded-For": "1.2.3.4"})) > 1
            https = c.get("/healthz", headers={"X-Forwarded-Proto": "https"})
            assert "strict-transport-security" not in https.headers  # the claimed scheme is ignored too
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(20)


def test_bad_trusted_proxies_setting_is_refused(env_database):
    if not env_database.startswith("sqlite"):
        pytest.skip("a setting check before the database is used")
    r = subprocess.run(
        [sys.executable, "-m", "carewatch", "serve", "--port", str(free_port())],
        env={**os.environ, "CAREWATCH_TRUSTED_PROXIES": "10.0.0.1, *"},
        capture_output=True,
        text=True,
        timeout=60,
    )  # a wildcard would trust every client's headers
    assert r.returncode == 2 and "not an IP address or CIDR" in r.stderr and "Traceback" not in r.stderr


# --- item 6: the password change is throttled like logins ---------------------------------------


def test_password_change_is_throttled(site, password):
    """The probe: 30 wrong current passwords, then the right one succeeded. Now (defaults) the right one waits."""
    url = site.api("/auth/password")
    new = "a brand new passphrase here"
    codes = [
        site.http.post(
            url, headers=site.h["nurse"], json={"current_password": f"guess {i}", "new_password": new}
        ).status_code
        for i in range(30)
    ]
    assert codes[:3] == [403] * 3 and set(codes[3:]) == {429}
    r = site.http.post(url, headers=site.h["nurse"], json={"current_password": password, "new_password": new})
    assert 1 <= retry_after(r) <= 300
    with client_at(site, "127.0.0.7") as elsewhere:
        assert login(elsewhere, "nurse", new).status_code == 401  # the password did not change
        assert login(elsewhere, "nurse", password).status_code == 200


def test_password_change_delay_passes(database_url, request, password, monkeypatch, login_clock):
    site = site_with(request, monkeypatch)
    url = site.api("/auth/password")
    new = "a brand new passphrase here"
    for _ in range(2):
        r = site.http.post(url, headers=site.h["rel1"], json={"current_password": "nope", "new_password": new})
        assert r.status_code == 403
    wait = retry_after(
        site.http.post(url, headers=site.h["rel1"], json={"current_password": password, "new_password": new})
    )
    # the wrong current passwords of the session count for logins of the pair too (a guess is a guess)
    assert retry_after(login(site.http, "rel1", password)) >= 1
    with client_at(site, "127.0.0.6") as elsewhere:  # the user+address pair only
        assert login(elsewhere, "rel1", password).status_code == 200
    login_clock.advance(wait + 0.1)
    r = site.http.post(url, headers=site.h["rel1"], json={"current_password": password, "new_password": new})
    assert r.status_code == 204, r.text
    assert login(site.http, "rel1", new).status_code == 200


# --- item 12: password strength, control characters, case-insensitive usernames ----------------

WEAK = [
    "aaaaaaaaaaaa",
    "123456789012",
    " " * 12,
    "password1234",
    "qwertyuiopas",
    "iloveyou2026",
    "carewatch2026",
    "margaret.smith1",
    "margaretsmith",
    "Margaret1960",
]
FORBIDDEN = [
    "correct\x00horse battery",
    "correct horse\x07battery",
    "correct horse\x85battery",
    "correct horse battery\u202e",
    "\ufeffcorrect horse battery",
]


def _create(site, username: str, password: str, display_name: str = "", role: str = "nurse") -> httpx.Response:
    return site.http.post(
        site.api("/users"),
        headers=site.h["admin"],
        json={"username": username, "password": password, "role": role, "display_name": display_name},
    )


def _problem(r: httpx.Response, field: str) -> str:
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["errors"][0]["loc"][-1] == field
    assert field in body["detail"]
    return body["detail"]


def test_weak_passwords_are_refused_with_a_reason(site):
    for weak in WEAK:  # the probe's, common ones, and ones made of the username or display name
        detail = _problem(_create(site, "margaret.smith", weak, "Margaret Smith"), "password")
        assert "too easy to guess" in detail or "at least 12 characters" in detail, weak
        assert any(
            word in detail
            for word in (
                "Repeat",
                "common",
                "Add another word",
                "Avoid",
                "Sequences",
                "at least 12",
                "Straight rows",
                "Dates",
                "names",
            )
        ), detail


def test_weak_password_reasons_are_zxcvbn_feedback(site):
    assert "Repeats like" in _problem(_create(site, "x1", "aaaaaaaaaaaa"), "password")
    assert "common" in _problem(_create(site, "x2", "123456789012"), "password")
    assert "at least 12 characters" in _problem(_create(site, "x3", " " * 30), "password")  # spaces count once


def test_control_and_invisible_characters_are_refused_in_passwords(site):
    for bad in FORBIDDEN:
        detail = _problem(_create(site, "zed", bad), "password")
        assert "control or invisible characters" in detail and "U+" in detail, bad


def test_strong_and_unicode_passwords_are_accepted(site, password):
    assert _create(site, "ok1", password).status_code == 201  # the suite's password
    assert _create(site, "ok2", "Zürich 🦊 Regenschirm").status_code == 201
    assert _create(site, "ok3", "👩\u200d👩\u200d👧 family trip fjord").status_code == 201  # ZWJ is part of emoji
    assert login(site.http, "ok2", "Zürich 🦊 Regenschirm").status_code == 200
    _problem(_create(site, "ok4", "x" * 129 + " horse battery"), "password")  # ASVS 2.1.2: at most 128


def test_weak_new_passwords_are_refused_everywhere(site, password):
    uid = site.users["nurse"]
    r = site.http.patch(site.api(f"/users/{uid}"), headers=site.h["admin"], json={"password": "1234567890ab"})
    _problem(r, "password")
    r = site.http.post(
        site.api("/auth/password"),
        headers=site.h["rel2"],
        json={"current_password": password, "new_password": "rel2rel2rel2"},
    )
    assert "too easy to guess" in _problem(r, "new_password")
    r = site.http.post(
        site.api("/auth/password"),
        headers=site.h["rel2"],
        json={"current_password": password, "new_password": "abc\x00defghijklmnop"},
    )
    _problem(r, "new_password")


def test_usernames_are_unique_without_regard_to_case(site, password):
    for twin in ("ADMIN", "Admin", "ａｄｍｉｎ"):  # the last one: full-width letters, NFKC → admin
        assert "username taken" in _problem(_create(site, twin, "a different passphrase"), "username")
    r = _create(site, "Zoe.Day", "another long passphrase", "Zoe Day")
    assert r.status_code == 201 and r.json()["username"] == "Zoe.Day"
    assert "username taken" in _problem(_create(site, "zoe.day", "another long passphrase"), "username")
    # logins find the account by its folded name
    for spelling in ("ADMIN", "Admin", "ａｄｍｉｎ"):
        r = login(site.http, spelling, password)
        assert r.status_code == 200 and r.json()["user"]["username"] == "admin", spelling
    assert login(site.http, "ZOE.DAY", "another long passphrase").json()["user"]["username"] == "Zoe.Day"


def test_usernames_with_control_characters_or_spaces_are_refused(site):
    for bad in ("bad\x00name", "bad\u200bname", "two words", "tab\tname", "x" * 65, ""):
        _problem(_create(site, bad, "a perfectly fine passphrase"), "username")


def test_case_variants_share_one_throttle(database_url, request, password, monkeypatch):
    site = site_with(request, monkeypatch, THROTTLE_BASE_DELAY_S=30, THROTTLE_MAX_DELAY_S=30)
    assert login(site.http, "NURSE", "wrong").status_code == 401
    assert login(site.http, "Nurse", "wrong").status_code == 401
    assert retry_after(login(site.http, "nurse", password)) > 1


def test_the_database_refuses_a_folded_twin(site):
    with pytest.raises(IntegrityError), site.db.write() as s:
        accounts_repo.create_user(s, "NURSE", "x", "nurse")


def test_cli_user_create_uses_the_same_rules(site, capsys, monkeypatch):
    from carewatch.cli import main

    def create(username: str, pw: str) -> tuple[int, str]:
        monkeypatch.setattr("sys.stdin", _Stdin(pw + "\n"))
        code = main(
            ["user", "create", "--role", "nurse", "--username", username, "--password-stdin", "--database", site.db.url]
        )
        return code, capsys.readouterr().err

    code, err = create("NURSE", "a perfectly fine passphrase")
    assert code == 2 and "username taken" in err
    code, err = create("night.nurse", "night.nurse1")
    assert code == 2 and "too easy to guess" in err
    code, err = create("night\x01nurse", "a perfectly fine passphrase")
    assert code == 2 and "control or invisible" in err
    assert create("Night.Nurse", "a perfectly fine passphrase")[0] == 0
    assert login(site.http, "night.nurse", "a perfectly fine passphrase").status_code == 200


class _Stdin:
    def __init__(self, text: str) -> None:
        self._lines = text.splitlines(keepends=True)

    def readline(self) -> str:
        return self._lines.pop(0) if self._lines else ""

    def isatty(self) -> bool:
        return False


# --- migration 0010 on an existing database -------------------------------------------------------


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def url_at_0009(request, tmp_path):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'old.sqlite'}"
        migrate.upgrade(url, "0009")
        yield url
        return
    name = f"carewatch_mig_{uuid.uuid4().hex[:10]}"
    url = create_postgres_database(PG_ADMIN_DSN, name)
    try:
        migrate.upgrade(url, "0009")
        yield url
    finally:
        drop_postgres_database(PG_ADMIN_DSN, name)


def test_migration_folds_existing_usernames_and_renames_collisions(url_at_0009, caplog):
    engine = create_engine(Database(url_at_0009).url)
    insert = text(
        "INSERT INTO users (username, display_name, role, password_hash, created_at, password_changed_at) "
        "VALUES (:u, '', :r, 'h', CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"
    )
    with engine.begin() as c:
        for username in ("admin", "Nurse", "ADMIN", "ADMIN-3", "Bob", "ＡＤＭＩＮ"):
            c.execute(insert, {"u": username, "r": "admin"})
        c.execute(
            text(
                "INSERT INTO user_sessions (token_hash, user_id, kind, created_at, expires_at, last_seen_at, "
                "address, user_agent) VALUES ('t', 3, 'bearer', CURRENT_TIMESTAMP, CURRENT_TIMESTAMP, "
                "CURRENT_TIMESTAMP, '', '')"
            )
        )
    caplog.set_level(logging.WARNING, logger="carewatch.migrations")
    migrate.upgrade(url_at_0009)
    with engine.connect() as c:
        rows = c.execute(text("SELECT id, username, username_folded FROM users ORDER BY id")).all()
        sessions = c.execute(text("SELECT user_id FROM user_sessions")).scalars().all()
    assert [tuple(r) for r in rows] == [
        (1, "admin", "admin"),
        (2, "Nurse", "nurse"),
        (3, "ADMIN-3-2", "admin-3-2"),  # "ADMIN-3" was taken by user 4
        (4, "ADMIN-3", "admin-3"),
        (5, "Bob", "bob"),
        (6, "ＡＤＭＩＮ-6", "admin-6"),
    ]
    assert sessions == [3]  # the renamed account keeps its sessions (no table rebuild)
    warned = " ".join(r.getMessage() for r in caplog.records if r.name == "carewatch.migrations")
    assert "'ADMIN' (user 3)" in warned and "'ADMIN-3-2'" in warned and "(user 6)" in warned
    with pytest.raises(IntegrityError), engine.begin() as c:
        c.execute(insert, {"u": "BOB", "r": "nurse"})
        c.execute(text("UPDATE users SET username_folded = 'bob' WHERE username = 'BOB'"))
    db = Database(url_at_0009)
    with db.session() as s:
        assert accounts_repo.user_by_username(s, "nURSE").id == 2
    db.dispose()
    migrate.downgrade(url_at_0009, "0009")  # and back
    migrate.upgrade(url_at_0009)
    engine.dispose()


# --- helpers ---------------------------------------------------------------------------------------


class _Server:
    """``create_app()`` under uvicorn with the options of ``carewatch serve`` (proxy handling included)."""

    def __init__(self) -> None:
        import uvicorn

        from carewatch.accounts.settings import AuthSettings
        from carewatch.api.app import create_app
        from carewatch.api.cli import proxy_options

        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        config = uvicorn.Config(
            create_app(),
            host="127.0.0.1",
            port=self.port,
            log_level="warning",
            server_header=False,
            **proxy_options(AuthSettings().trusted_proxies),
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, daemon=True)
        self._thread.start()
        wait_until_serving(self.url)

    def stop(self) -> None:
        self._server.should_exit = True
        self._thread.join(10)


def _serve_like_carewatch(monkeypatch) -> _Server:
    monkeypatch.delenv("FORWARDED_ALLOW_IPS", raising=False)
    return _Server()
