"""The window planner's rules without a database (``carewatch.windows.planner``)."""

from __future__ import annotations

from dataclasses import replace
from datetime import UTC, datetime, timedelta

from carewatch.windows.enums import WindowStatus
from carewatch.windows.planner import (
    Assignment,
    PlanChunk,
    PlanWindow,
    assignment_pieces,
    cells_of,
    floor_time,
    openings,
    planned_chunks,
    stale_by_context,
)

T0 = datetime(2026, 12, 1, 10, 0, tzinfo=UTC)
WINDOW_S, CONTEXT_S = 600.0, 60.0
BOARD = 7
WORN = {BOARD: [Assignment(T0 - timedelta(days=1), None, 42)]}


def at(s: float) -> datetime:
    return T0 + timedelta(seconds=s)


def chunk(start_s: float, end_s: float, *, received_s: float = 0.0, chunk_id: int = 1) -> PlanChunk:
    return PlanChunk(BOARD, at(start_s), at(end_s), at(received_s), chunk_id)


def window(
    start_s: float,
    *,
    status: str = WindowStatus.DONE,
    received_s: float = 0.0,
    analysed_s: float | None = 0.0,
    window_id: int = 100,
) -> PlanWindow:
    analysed = None if analysed_s is None else at(analysed_s)
    return PlanWindow(window_id, BOARD, at(start_s), at(start_s + WINDOW_S), status, analysed, at(received_s), 42, 3)


def test_floor_time_is_on_the_utc_grid():
    assert floor_time(at(599.9), WINDOW_S) == T0
    assert floor_time(at(600), WINDOW_S) == at(600)
    assert floor_time(at(-0.001), WINDOW_S) == at(-600)


def test_a_chunk_inside_one_cell_opens_that_window_and_is_in_the_context_of_its_neighbour():
    cells = cells_of([chunk(570, 590, received_s=5)], WORN, window_s=WINDOW_S, context_s=CONTEXT_S)
    assert cells.latest == {(BOARD, T0): at(5)}
    assert cells.near == {(BOARD, at(600)): at(5)}  # 570 s lies within 60 s of the next window's start
    assert cells.own_starts == {(BOARD, T0): [1]}
    assert cells.spans[(BOARD, T0)] == (at(600), 42)


def test_a_chunk_across_a_boundary_lies_in_both_windows_and_starts_in_the_first():
    cells = cells_of([chunk(590, 610)], WORN, window_s=WINDOW_S, context_s=CONTEXT_S)
    assert set(cells.latest) == {(BOARD, T0), (BOARD, at(600))}
    assert cells.own_starts == {(BOARD, T0): [1]}
    assert cells.near == {}


def test_the_newest_receipt_of_a_window_wins():
    chunks = [chunk(10, 20, received_s=9, chunk_id=1), chunk(30, 40, received_s=3, chunk_id=2)]
    assert cells_of(chunks, WORN, window_s=WINDOW_S, context_s=CONTEXT_S).latest[(BOARD, T0)] == at(9)


def test_a_change_of_hands_cuts_the_cell_into_windows_of_each_patient():
    handed = {BOARD: [Assignment(at(-3600), at(300), 42), Assignment(at(300), None, 43)]}
    assert assignment_pieces(handed[BOARD], T0, at(600)) == [(T0, at(300), 42), (at(300), at(600), 43)]
    cells = cells_of([chunk(100, 500)], handed, window_s=WINDOW_S, context_s=CONTEXT_S)
    assert cells.spans == {(BOARD, T0): (at(300), 42), (BOARD, at(300)): (at(600), 43)}
    nobody = {BOARD: [Assignment(at(200), None, 43)]}
    assert assignment_pieces(nobody[BOARD], T0, at(600)) == [(T0, at(200), None), (at(200), at(600), 43)]


def test_openings_wait_for_the_context_and_skip_windows_that_saw_the_chunk():
    cells = cells_of([chunk(10, 20, received_s=50)], WORN, window_s=WINDOW_S, context_s=CONTEXT_S)
    now = at(30)
    (new,) = openings(cells, {}, context_s=CONTEXT_S, grace_s=5.0, reopen_delay_s=2.0, now=now)
    assert (new.start_at, new.end_at, new.patient_id, new.latest_received_at) == (T0, at(600), 42, at(50))
    assert new.ready_at == at(600 + CONTEXT_S + 5.0)  # the next window's first minute is the context
    seen = {(BOARD, T0): window(0, received_s=50)}
    assert openings(cells, seen, context_s=CONTEXT_S, grace_s=5.0, reopen_delay_s=2.0, now=now) == []
    older = {(BOARD, T0): window(0, received_s=49)}
    (again,) = openings(cells, older, context_s=CONTEXT_S, grace_s=5.0, reopen_delay_s=2.0, now=at(10_000))
    assert again.ready_at == at(10_002)  # a re-opened window waits reopen_delay_s after now


def test_a_reopened_window_keeps_the_patient_it_was_planned_for():
    cells = cells_of([chunk(10, 20, received_s=50)], WORN, window_s=WINDOW_S, context_s=CONTEXT_S)
    planned = {(BOARD, T0): replace(window(0, received_s=1), patient_id=41)}  # the board changed hands since
    (o,) = openings(cells, planned, context_s=CONTEXT_S, grace_s=0.0, reopen_delay_s=0.0, now=T0)
    assert o.patient_id == 41


def test_a_done_window_whose_context_gained_a_newer_chunk_is_stale():
    cells = cells_of([chunk(610, 620, received_s=100)], WORN, window_s=WINDOW_S, context_s=CONTEXT_S)
    assert (BOARD, T0) in cells.near
    assert stale_by_context(cells, {(BOARD, T0): window(0, analysed_s=99)}) == [100]
    assert stale_by_context(cells, {(BOARD, T0): window(0, analysed_s=101)}) == []  # analysed after it arrived
    pending = window(0, status=WindowStatus.PENDING, analysed_s=99)
    assert stale_by_context(cells, {(BOARD, T0): pending}) == []  # it will read the chunk anyway


def test_chunks_touching_a_running_window_are_not_reported_as_planned():
    chunks = [chunk(10, 20, chunk_id=1), chunk(1210, 1220, chunk_id=2)]
    cells = cells_of(chunks, WORN, window_s=WINDOW_S, context_s=CONTEXT_S)
    read = {1: at(0), 2: at(0)}
    running = {(BOARD, T0): window(0, status=WindowStatus.RUNNING)}
    assert planned_chunks(cells, running, read) == {2: at(0)}
    assert planned_chunks(cells, {}, read) == read
