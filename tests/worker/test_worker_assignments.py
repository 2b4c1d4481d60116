"""Windows and changes of hands: a board reassigned in the middle of a window, and late chunks seen
by a neighbour's context."""

from __future__ import annotations

import threading
from datetime import timedelta

import pytest
from sqlalchemy import func, select

from carewatch.alerts import repository as alerts_repo
from carewatch.devices import repository as devices_repo
from carewatch.ingest.models import FrameChunk
from carewatch.patients import repository as patients_repo
from carewatch.sim import simulate
from carewatch.windows import repository as windows_repo
from carewatch.windows.models import AnalysisWindow, Bout, DailySummary, WindowResult
from carewatch.worker.loop import Worker
from tests.support.worker import PEPPER, T0, add_board, fast_settings, hook_settings, ingest_sim


@pytest.fixture(scope="module")
def pacing():
    return simulate("pacing", seed=1, duration_s=240)


def _run(worker):
    worker.run(threading.Event(), until_idle=True)


def _windows(db):
    with db.session() as s:
        return [
            ((w.start_at - T0).total_seconds(), (w.end_at - T0).total_seconds(), w.patient_id, w.status)
            for w in s.scalars(select(AnalysisWindow).order_by(AnalysisWindow.start_at))
        ]


@pytest.mark.parametrize("planned_before", [True, False], ids=["window-planned-before", "assignment-known-first"])
def test_reassignment_mid_window_cuts_the_window(db, pacing, planned_before):
    a, device = add_board(db, pacing, serial="R", radio_id=11)
    with db.write() as s:
        b = patients_repo.create_patient(s, "Patient R2").id
    cut = T0 + timedelta(seconds=85.5)
    worker = Worker(db, PEPPER, fast_settings(), hook_settings())
    if planned_before:  # the live case: the window exists (its first chunks came) when the board changes hands
        ingest_sim(db, device, pacing, hi_s=70)
        worker.plan()
        assert [(w[0], w[1], w[2]) for w in _windows(db)] == [(0, 60, a), (60, 120, a)]
    with db.write() as s:
        devices_repo.assign_device(s, device, b, cut)
    ingest_sim(db, device, pacing, lo_s=70 if planned_before else 0)
    _run(worker)
    assert _windows(db) == [
        (0, 60, a, "done"),
        (60, 85.5, a, "done"),
        (85.5, 120, b, "done"),
        (120, 180, b, "done"),
        (180, 240, b, "done"),
    ]
    with db.session() as s:
        results = {(r.start_at - T0).total_seconds(): r for r in s.scalars(select(WindowResult))}
        assert (len(results[60].speed_1hz_mps), len(results[85.5].speed_1hz_mps)) == (26, 35)
        assert results[60].patient_id == a and results[85.5].patient_id == b
        assert results[60].covered_s == pytest.approx(25.5, abs=0.3)
        assert results[85.5].covered_s == pytest.approx(34.5, abs=0.3)
        for bout in s.scalars(select(Bout)):  # every bout belongs to who wore the board when it started
            assert bout.patient_id == (a if bout.start_at < cut else b)
        days = {d.patient_id: d for d in s.scalars(select(DailySummary))}
        assert days[a].covered_min == pytest.approx(85.5 / 60, abs=0.02)
        assert days[b].covered_min == pytest.approx(154.5 / 60, abs=0.02)
        assert s.scalar(select(func.count(FrameChunk.id)).where(FrameChunk.analysed_at.is_(None))) == 0
    _run(worker)  # nothing left to do, nothing duplicated
    assert len(_windows(db)) == 5


def test_chunk_stamped_before_but_committed_after_a_neighbours_analysis_reopens_it(db, pacing):
    _, device = add_board(db, pacing, serial="L", radio_id=12)
    ingest_sim(db, device, pacing, hi_s=62)
    ingest_sim(db, device, pacing, lo_s=70, hi_s=120, start_seq=0)  # 62..70 s still on its way
    worker = Worker(db, PEPPER, fast_settings(), hook_settings())
    _run(worker)
    with db.session() as s:
        first, _second = s.scalars(select(AnalysisWindow).order_by(AnalysisWindow.start_at)).all()
        first_analysed = first.analysed_at
    # The ingest of 62..70 s began before the first window's analysis and committed after it: its
    # received_at (the start of the ingest) is older than the analysis, though the analysis never saw it.
    ingest_sim(db, device, pacing, lo_s=62, hi_s=70)
    with db.write() as s:
        s.execute(
            FrameChunk.__table__.update()
            .where(FrameChunk.received_at > first_analysed)
            .values(received_at=first_analysed - timedelta(seconds=1))
        )
    assert worker.plan(full=True) == 2  # its own window and the neighbour whose context holds it
    assert {w[3] for w in _windows(db)} == {"pending"}
    _run(worker)
    with db.session() as s:
        ws = s.scalars(select(AnalysisWindow).order_by(AnalysisWindow.start_at)).all()
        assert [(w.status, w.completed_runs) for w in ws] == [("done", 2), ("done", 2)]
        assert s.get(WindowResult, ws[1].id).speed_1hz_mps[2:10].count(None) == 0  # the frames were analysed
        assert s.scalar(select(func.count(FrameChunk.id)).where(FrameChunk.analysed_at.is_(None))) == 0
    assert worker.plan(full=True) == 0  # and nothing is re-opened again


def test_grown_counts_several_windows_in_one_statement(db, pacing):

    _, device = add_board(db, pacing, serial="G", radio_id=13)
    ingest_sim(db, device, pacing, hi_s=62)
    ingest_sim(db, device, pacing, lo_s=70, hi_s=180, start_seq=0)
    _run(Worker(db, PEPPER, fast_settings(), hook_settings()))
    with db.session() as s:
        ws = s.scalars(select(AnalysisWindow).order_by(AnalysisWindow.start_at)).all()
        assert len(ws) == 3 and all(w.chunks_seen for w in ws)
        assert windows_repo._grown(s, ws, timedelta(seconds=15)) == []
    ingest_sim(db, device, pacing, lo_s=62, hi_s=70)
    with db.session() as s:  # in the first window's context and the second window: not the third's
        assert sorted(windows_repo._grown(s, ws, timedelta(seconds=15))) == [ws[0].id, ws[1].id]


def test_corrected_assignment_moves_the_results_on_reanalysis(db, pacing):
    from carewatch.devices.models import DeviceAssignment

    a, device = add_board(db, pacing, serial="C2", radio_id=14)
    ingest_sim(db, device, pacing, hi_s=120)
    worker = Worker(db, PEPPER, fast_settings(), hook_settings())
    _run(worker)
    with db.session() as s:
        assert s.get(DailySummary, 1).covered_min == pytest.approx(2.0, abs=0.05)
    with db.write() as s:  # the board was in fact given to the patient only at T0 + 60 s: re-analyse
        s.execute(
            DeviceAssignment.__table__.update()
            .where(DeviceAssignment.device_id == device)
            .values(start_at=T0 + timedelta(seconds=60))
        )
        windows_repo.hold_all_windows(s, T0)
    _run(worker)
    assert [(w[0], w[1], w[2], w[3]) for w in _windows(db)] == [(0, 60, None, "skipped"), (60, 120, a, "done")]
    with db.session() as s:
        assert [(r.start_at - T0).total_seconds() for r in s.scalars(select(WindowResult))] == [60]
        assert all(b.start_at >= T0 + timedelta(seconds=60) for b in s.scalars(select(Bout)))
        (day,) = s.scalars(select(DailySummary)).all()
        assert day.patient_id == a and day.covered_min == pytest.approx(1.0, abs=0.05)


def _correct(db, device, patient, since) -> int:
    """What the API does for a back-dated assignment (``patient`` None: unassign); returns windows re-queued."""
    from carewatch.devices.service import changed_hands

    with db.write() as s:
        if patient is None:
            devices_repo.end_assignment(s, device, since)
        else:
            devices_repo.assign_device(s, device, patient, since)
        return changed_hands(s, device, since, hook_settings())[0]


def test_corrected_assignment_withdraws_the_wrong_patients_alerts(db, pacing):
    from carewatch.webhooks.enums import EventType
    from carewatch.webhooks.models import WebhookDelivery
    from carewatch.webhooks.service import subscribe

    a, device = add_board(db, pacing, serial="W", radio_id=15, thresholds={"wandering_min_s": 120})
    with db.write() as s:
        sent, _ = subscribe(s, PEPPER, hook_settings(), a, "http://127.0.0.1:9/hook")
        b = patients_repo.create_patient(s, "Patient W2").id
        alerts_repo.set_thresholds(s, b, {"wandering_min_s": 120})
    ingest_sim(db, device, pacing)
    worker = Worker(db, PEPPER, fast_settings(batch_windows=1), hook_settings())
    _run(worker)
    with db.write() as s:
        (wander,) = alerts_repo.list_alerts(s, a, kind="wandering")
        assert wander.status == "open"
        _later, _ = subscribe(s, PEPPER, hook_settings(), a, "http://127.0.0.1:9/later")  # never sent the alert
    assert _correct(db, device, b, T0 - timedelta(minutes=30)) == 4  # the board was b's all along
    with db.session() as s:  # withdrawn at once, in the correction's transaction
        (withdrawn,) = alerts_repo.list_alerts(s, a, kind="wandering")
        assert withdrawn.status == "resolved" and withdrawn.resolve_note.startswith("withdrawn")
        assert [e.action for e in alerts_repo.audit_trail(s, withdrawn.id)][-1] == "withdrawn"
        deliveries = s.scalars(select(WebhookDelivery).order_by(WebhookDelivery.id))
        assert [(d.subscription_id, d.event_type) for d in deliveries] == [
            (sent.id, "alert.created"),
            (sent.id, EventType.ALERT_WITHDRAWN),
        ]  # to who was sent the alert, not to `later`
    _run(worker)  # the re-analysis gives b the results and b's own alert
    with db.session() as s:
        (moved,) = alerts_repo.list_alerts(s, b, kind="wandering")
        assert moved.status == "open"
        assert {r.patient_id for r in s.scalars(select(WindowResult))} == {b}
        assert {d.patient_id for d in s.scalars(select(DailySummary)) if d.covered_min > 0} == {b}


def test_correction_keeps_an_episode_that_began_before_it(db, pacing):

    a, device = add_board(db, pacing, serial="E", radio_id=18, thresholds={"wandering_min_s": 120})
    with db.write() as s:
        b = patients_repo.create_patient(s, "Patient E2").id
    ingest_sim(db, device, pacing)
    _run(Worker(db, PEPPER, fast_settings(), hook_settings()))
    _correct(db, device, b, T0 + timedelta(seconds=150))  # a paced from the start; b took the board later
    with db.session() as s:
        (wander,) = alerts_repo.list_alerts(s, a, kind="wandering")
        assert wander.status == "open"


def test_corrected_assignment_withdraws_a_fast_path_fall_from_the_wrong_patient(db):
    from carewatch.store.models import utcnow

    sim = simulate("fall", seed=1)
    start = utcnow() - timedelta(seconds=150)
    a, device = add_board(db, sim, serial="FW", radio_id=16, start_at=start)
    worker = Worker(db, PEPPER, fast_settings(), hook_settings())
    ingest_sim(db, device, sim, start_at=start)
    assert worker.scan_falls() == 1  # raised at once for a, before any window
    _correct(db, device, None, start - timedelta(minutes=5))  # in fact nobody wore the board
    with db.session() as s:
        (wrong,) = alerts_repo.list_alerts(s, a, kind="fall")
        assert wrong.window_id is None and wrong.evidence["device_id"] == device
        assert wrong.status == "resolved" and wrong.resolve_note.startswith("withdrawn")


def test_assignment_backdated_into_a_window_withdraws_only_what_happened_after_it(db):

    sim = simulate("fall", seed=1)  # impact at 9.9 s
    a, device = add_board(db, sim, serial="FC", radio_id=17)
    with db.write() as s:
        b = patients_repo.create_patient(s, "Patient FC2").id
    ingest_sim(db, device, sim)
    worker = Worker(db, PEPPER, fast_settings(), hook_settings())
    _run(worker)  # the fast path raises the fall for a, the window path confirms it
    with db.session() as s:
        (fall,) = alerts_repo.list_alerts(s, a, kind="fall")
        assert fall.evidence["windows"] and fall.status == "open"
    assert _correct(db, device, b, T0 + timedelta(seconds=5)) == 1  # b had the board 5 s in, before the fall
    _run(worker)
    assert [(w[0], w[1], w[2], w[3]) for w in _windows(db)] == [(0, 5, a, "done"), (5, 60, b, "done")]
    with db.session() as s:
        (withdrawn,) = alerts_repo.list_alerts(s, a, kind="fall")
        assert withdrawn.status == "resolved" and withdrawn.resolve_note.startswith("withdrawn")
        (moved,) = alerts_repo.list_alerts(s, b, kind="fall")
        assert moved.status == "open" and abs((moved.start_at - T0).total_seconds() - 9.9) < 1.0
