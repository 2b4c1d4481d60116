"""Property-based run of the OpenAPI schema against a real uvicorn: no request may get a 5xx.

Bounded: at most ``MAX_EXAMPLES`` generated requests per operation, as an
admin (the role that reaches every operation), on SQLite.  The operations
that end the admin's own session (logout, password change, user updates
that could reset the admin's password) are covered by their own tests.
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import (
    allow_header_conformance,
    content_type_conformance,
    negative_data_rejection,
    not_a_server_error,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
    unsupported_method,
)

from carewatch.accounts import service
from carewatch.accounts.settings import AuthSettings
from carewatch.devices import repository as devices_repo
from carewatch.patients import repository as patients_repo
from carewatch.store.db import Database
from carewatch.store.models import utcnow

MAX_EXAMPLES = 15
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    negative_data_rejection,
    allow_header_conformance,
    unsupported_method,
]
SKIP = {
    ("GET", "/readyz"),  # 503 without a worker is its purpose (test_api_health)
    ("POST", "/api/v1/auth/logout"),
    ("POST", "/api/v1/auth/password"),
    ("PATCH", "/api/v1/users/{user_id}"),
}


@pytest.fixture
def seeded_server(env_database, monkeypatch, request):
    if not env_database.startswith("sqlite"):
        pytest.skip("one backend is enough for the fuzz run (the suite's time budget)")
    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "true")
    db = Database(env_database)
    with db.write() as s:
        service.new_user(s, "admin", "fuzz-admin-password", "admin", AuthSettings())
        rel = service.new_user(s, "rel", "fuzz-relative-pass", "relative", AuthSettings())
        p = patients_repo.create_patient(s, "Fuzz Patient")
        patients_repo.link_relative(s, p.id, rel.id)
        d = devices_repo.register_device(s, serial_number="F-1", radio_id=1, separation_m=0.1)
        devices_repo.assign_device(s, d.id, p.id, utcnow())
    db.dispose()
    return request.getfixturevalue("live_server")


@pytest.mark.slow
def test_no_server_errors(seeded_server):
    import httpx

    base = seeded_server.url
    token = httpx.post(
        f"{base}/api/v1/auth/token", json={"username": "admin", "password": "fuzz-admin-password"}
    ).json()["access_token"]
    headers = {"Authorization": f"Bearer {token}"}
    schema = schemathesis.openapi.from_url(f"{base}/openapi.json", headers=headers)
    failures, ran = [], 0
    for result in schema.get_all_operations():
        op = result.ok()
        if (op.method.upper(), op.path) in SKIP:
            continue
        ran += 1
        for mode in GenerationMode:  # valid requests, and requests the schema forbids (must be refused, 4xx)

            @settings(
                max_examples=MAX_EXAMPLES,
                deadline=None,
                derandomize=True,
                database=None,
                phases=[Phase.explicit, Phase.generate],
                suppress_health_check=list(HealthCheck),
            )
            @given(case=op.as_strategy(generation_mode=mode))
            def run(case):
                case.call_and_validate(base_url=base, headers=headers, checks=CHECKS)

            try:
                run()
            except Unsatisfiable:  # nothing the schema forbids can be sent (no parameters, no body)
                assert mode is GenerationMode.NEGATIVE, op.path
            except (Exception, BaseExceptionGroup) as exc:  # every operation's failures, reported together
                failures.append(f"{op.method.upper()} {op.path} ({mode.value}): {_summary(exc)}")
    assert ran > 60
    assert not failures, "\n\n".join(failures)
    # the admin's session survived the run (nothing revoked it behind our back)
    assert httpx.get(f"{base}/api/v1/auth/me", headers=headers).status_code == 200


def _summary(exc: BaseException) -> str:
    """The distinct failures of one operation, one line each (schemathesis groups them)."""
    found = exc.exceptions if isinstance(exc, BaseExceptionGroup) else [exc]
    return "; ".join(
        f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"
        + (f" ({' '.join(str(e).split())[:300]})" if len(str(e).splitlines()) > 1 else "")
        for e in found
    )
