"""Webhook subscriptions of a patient's alerts.

Relatives manage the subscriptions they created for their patients; admins
manage all; nurses read them.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Request, Response

from carewatch.alerts import service as alerts_service
from carewatch.api.auth.dependencies import CurrentUser, Principal, VisiblePatient
from carewatch.api.deps import SessionDep, SettingsDep, WriteSessionDep
from carewatch.api.problems import responses
from carewatch.errors import InputError
from carewatch.api.webhooks.schemas import (
    AttemptOut,
    DeliveryOut,
    SecretRotation,
    SubscriptionCreate,
    SubscriptionCreated,
    SubscriptionOut,
    TestSent,
)
from carewatch.store import accounts, registry

router = APIRouter(tags=["webhooks"], responses=responses(401))
SubId = Annotated[int, Path(ge=1, le=2**31 - 1)]


def _may_manage(user: Principal) -> None:
    if user.role == "nurse":
        raise HTTPException(403, "nurses can read subscriptions, not change them")


def _visible(session, user: Principal, subscription_id: int):
    sub = registry.get_subscription(session, subscription_id)
    if sub is None:
        raise HTTPException(404, "no such subscription")
    if not user.is_staff and (sub.created_by != user.username
                              or not accounts.is_linked(session, sub.patient_id, user.id)):
        raise HTTPException(404, "no such subscription")
    return sub


@router.get("/webhooks", response_model=list[SubscriptionOut], summary="Subscriptions I may see")
def list_all(user: CurrentUser, session: SessionDep) -> list[SubscriptionOut]:
    if user.is_staff:
        subs = registry.subscriptions(session, None)
    else:
        subs = registry.subscriptions(session, sorted(accounts.patients_of_relative(session, user.id)), user.username)
    return [SubscriptionOut.model_validate(s) for s in subs]


@router.get("/patients/{patient_id}/webhooks", response_model=list[SubscriptionOut], responses=responses(404),
            summary="The patient's subscriptions (a relative sees their own)")
def list_of_patient(patient: VisiblePatient, user: CurrentUser, session: SessionDep) -> list[SubscriptionOut]:
    subs = registry.subscriptions(session, [patient.id], None if user.is_staff else user.username)
    return [SubscriptionOut.model_validate(s) for s in subs]


@router.post("/patients/{patient_id}/webhooks", response_model=SubscriptionCreated, status_code=201,
             responses=responses(403, 404, 422), summary="Subscribe an endpoint to the patient's alerts")
def create(request: Request, patient: VisiblePatient, body: SubscriptionCreate, user: CurrentUser,
           session: WriteSessionDep, settings: SettingsDep) -> SubscriptionCreated:
    _may_manage(user)
    try:
        sub, secret = alerts_service.subscribe(
            session, settings.pepper, request.app.state.webhook_settings, patient.id, body.url,
            kinds=list(body.kinds), min_severity=body.min_severity, description=body.description,
            created_by=user.username)
    except ValueError as exc:  # urlsplit: bad port, bad IPv6 literal
        if isinstance(exc, InputError):
            raise
        raise InputError(f"not a valid URL: {exc}", field="url") from None
    session.commit()
    return SubscriptionCreated(**SubscriptionOut.model_validate(sub).model_dump(), secret=secret)


@router.get("/webhooks/{subscription_id}", response_model=SubscriptionOut, responses=responses(404),
            summary="One subscription")
def get_one(subscription_id: SubId, user: CurrentUser, session: SessionDep) -> SubscriptionOut:
    return SubscriptionOut.model_validate(_visible(session, user, subscription_id))


@router.delete("/webhooks/{subscription_id}", status_code=204, responses=responses(403, 404),
               summary="Delete a subscription and its delivery log")
def delete(subscription_id: SubId, user: CurrentUser, session: WriteSessionDep) -> Response:
    _visible(session, user, subscription_id)
    _may_manage(user)
    registry.delete_subscription(session, subscription_id)
    session.commit()
    return Response(status_code=204)


@router.post("/webhooks/{subscription_id}/secret", response_model=SubscriptionCreated, responses=responses(403, 404, 422),
             summary="Rotate the signing secret (the new one is shown once; the old one signs beside it for a while)")
def rotate_secret(subscription_id: SubId, body: SecretRotation, user: CurrentUser, session: WriteSessionDep,
                  settings: SettingsDep) -> SubscriptionCreated:
    sub = _visible(session, user, subscription_id)
    _may_manage(user)
    secret = alerts_service.rotate_secret(session, settings.pepper, sub, overlap_s=body.overlap_hours * 3600.0)
    session.commit()
    return SubscriptionCreated(**SubscriptionOut.model_validate(sub).model_dump(), secret=secret)


@router.post("/webhooks/{subscription_id}/test", response_model=TestSent, status_code=202,
             responses=responses(403, 404, 409), summary="Queue a webhook.test message now")
def test_send(subscription_id: SubId, user: CurrentUser, session: WriteSessionDep) -> TestSent:
    sub = _visible(session, user, subscription_id)
    _may_manage(user)
    if sub.disabled_at is not None:
        raise HTTPException(409, f"the endpoint is disabled: {sub.disabled_reason}")
    delivery_id = alerts_service.send_test(session, subscription_id)
    session.commit()
    return TestSent(delivery_id=delivery_id)


@router.get("/webhooks/{subscription_id}/deliveries", response_model=list[DeliveryOut], responses=responses(404),
            summary="Newest deliveries with every attempt (status, latency, first bytes of the answer)")
def deliveries(subscription_id: SubId, user: CurrentUser, session: SessionDep, limit: int = 100
               ) -> list[DeliveryOut]:
    _visible(session, user, subscription_id)
    limit = max(1, min(limit, 1000))
    return [DeliveryOut(id=d.id, alert_id=d.alert_id, event_type=d.event_type, message_id=d.message_id,
                        status=d.status, attempts=d.attempts, next_attempt_at=d.next_attempt_at,
                        last_status_code=d.last_status_code, created_at=d.created_at, completed_at=d.completed_at,
                        log=[_attempt_seen_by(user, a) for a in attempts])
            for d, attempts in registry.recent_deliveries(session, subscription_id, limit)]


def _attempt_seen_by(user: Principal, attempt) -> AttemptOut:
    """Admins read the first bytes of the endpoint's answer; for anyone else a webhook must not be a way
    to read what some server answers (status, latency and error say whether delivery works)."""
    out = AttemptOut.model_validate(attempt)
    return out if user.role == "admin" else out.model_copy(update={"response_head": None})
