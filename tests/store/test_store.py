"""Storage: migrations, pragmas, idempotent chunked frames, gaps, calibrations, assignments, keys, retention."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from sqlalchemy import func, select, text

from carewatch.calibration import repository as calibration_repo
from carewatch.devices import repository as devices_repo
from carewatch.devices.models import Device
from carewatch.ingest import repository as ingest_repo
from carewatch.ingest.models import FrameChunk, IngestGap
from carewatch.patients import repository as patients_repo
from carewatch.store import migrate
from carewatch.store.codec import decode_counts, encode_counts
from carewatch.store.db import Database, create_postgres_database, drop_postgres_database
from tests.support.fixtures import PG_ADMIN_DSN

T0 = datetime(2026, 12, 1, 8, 0, tzinfo=UTC)
FS = 162.0


def walk(n: int, seed: int = 0, channels: int = 6) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(512 + np.cumsum(rng.integers(-3, 4, (n, channels)), axis=0), 0, 1023).astype(np.int16)


def run_at(seq: int, counts: np.ndarray, base_seq: int = 0) -> ingest_repo.FrameRun:
    return ingest_repo.FrameRun(seq, T0 + timedelta(seconds=(seq - base_seq) / FS), counts)


def ingest(session, device_id, runs, **kw):
    return ingest_repo.ingest_runs(session, {device_id: runs}, **kw)[device_id]


@pytest.fixture
def device(db):
    with db.write() as s:
        return devices_repo.register_device(s, serial_number="CW-0001", radio_id=0xC0FFEE, separation_m=0.1)


def test_codec_roundtrip_and_size():
    x = walk(1024)
    data = encode_counts(x)
    assert np.array_equal(decode_counts(data, 1024, 6), x)
    assert len(data) / 1024 <= 4.0
    extremes = np.array([[0, 1023, 0], [1023, 0, 1023], [0, 0, 0]])
    assert np.array_equal(decode_counts(encode_counts(extremes), 3, 3), extremes)


def test_migrations_up_down_up(database_url):
    assert migrate.is_current(database_url)
    migrate.downgrade(database_url, "base")
    assert not migrate.is_current(database_url)
    migrate.upgrade(database_url)
    assert migrate.is_current(database_url)


def test_upgrade_marks_earlier_calibrations_as_body_mounted(tmp_path):
    """Documents stored before ``mount`` existed were analysed as clothing boards, and stay so."""
    url = f"sqlite:///{tmp_path / 'm.sqlite'}"
    migrate.upgrade(url, "0007")
    db = Database(url)
    old = {
        "zero_counts": [512] * 6,
        "counts_per_mps2": [17.4] * 6,
        "misalignment_rad": 0.0,
        "separation_m": 0.1,
        "sampling_hz": 162.0,
    }
    with db.write() as s:  # the schema of 0007: a device row as it was then
        device_id = _old_device(s, "CW-OLD", 7, 2)
        calibration_repo.add_calibration(s, device_id, old, effective_from=T0)
        calibration_repo.add_calibration(s, device_id, {**old, "mount": "foot"}, effective_from=T0 + timedelta(days=1))
    db.dispose()
    migrate.upgrade(url)
    db = Database(url)
    with db.session() as s:
        documents = [c.document for c in calibration_repo.calibration_history(s, device_id)]
    assert [d["mount"] for d in documents] == ["body", "foot"]
    assert {k: v for k, v in documents[0].items() if k != "mount"} == old
    db.dispose()


def _old_device(session, serial: str, radio_id: int, n_sensors: int) -> int:
    """A devices row written as the schema before board kinds had it (the ORM knows the newest columns only)."""
    session.execute(
        text(
            "INSERT INTO devices (serial_number, radio_id, n_sensors, separation_m, sampling_hz, created_at, "
            "frames_stored, frames_duplicate, frames_rejected, crc_errors) "
            "VALUES (:serial, :radio, :n, NULL, 162.0, :at, 0, 0, 0, 0)"
        ),
        {"serial": serial, "radio": radio_id, "n": n_sensors, "at": T0},
    )
    return int(session.execute(text("SELECT id FROM devices WHERE serial_number = :s"), {"s": serial}).scalar_one())


@pytest.fixture
def fresh_url(request, tmp_path, postgres_url):
    """An empty database: a SQLite file, or a new PostgreSQL database dropped afterwards."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'fresh.sqlite'}"
        return
    name = f"carewatch_test_{uuid.uuid4().hex[:10]}"
    yield create_postgres_database(PG_ADMIN_DSN, name)
    drop_postgres_database(PG_ADMIN_DSN, name)


@pytest.mark.parametrize("fresh_url", ["sqlite", "postgres"], indirect=True)
def test_upgrade_gives_earlier_boards_their_kind(fresh_url):
    """Boards stored before kinds existed are the paper's: pair with two accelerometers, single with one."""
    url = fresh_url
    migrate.upgrade(url, "0012")
    db = Database(url)
    with db.write() as s:
        ids = [_old_device(s, "CW-TWO", 21, 2), _old_device(s, "CW-ONE", 22, 1)]
    db.dispose()
    migrate.upgrade(url)
    db = Database(url)
    with db.session() as s:
        kinds = [devices_repo.get_device(s, i).kind for i in ids]
    assert kinds == ["pair", "single"]
    db.dispose()
    migrate.downgrade(url, "0012")  # the way back keeps the boards
    migrate.upgrade(url)


def test_sqlite_pragmas(tmp_path):
    url = f"sqlite:///{tmp_path / 'p.sqlite'}"
    migrate.upgrade(url)
    db = Database(url)
    with db.session() as s:
        assert s.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert s.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert s.execute(text("PRAGMA busy_timeout")).scalar() >= 5000
    db.dispose()


def test_ingest_is_idempotent_and_chunked(db, device):
    x = walk(3000)
    with db.write() as s:
        (out,) = ingest(s, device.id, [run_at(100, x)], chunk_frames=1024)
    assert (out.stored, out.duplicate) == (3000, 0)
    with db.write() as s:  # resend, partly overlapping and cut differently
        outs = ingest(s, device.id, [run_at(100, x[:1500]), run_at(1600, x[1500:])])
    assert [(o.stored, o.duplicate) for o in outs] == [(0, 1500), (0, 1500)]
    with db.session() as s:
        assert s.scalar(select(func.count(FrameChunk.id))) == 3
        frames = ingest_repo.load_frames(s, device.id, T0, T0 + timedelta(hours=1))
        dev = s.get(Device, device.id)
        assert (dev.frames_stored, dev.frames_duplicate, dev.last_seq) == (3000, 3000, 3099)
        assert ingest_repo.storage_stats(s)["bytes_per_frame"] <= 4.0
    assert np.array_equal(frames.seq, np.arange(100, 3100))
    assert np.array_equal(frames.counts, x)
    assert frames.t[0] == pytest.approx(T0.timestamp() + 100 / FS, abs=1e-6)
    assert np.allclose(np.diff(frames.t), 1 / FS, atol=2e-6)


def test_duplicates_inside_one_call(db, device):
    x = walk(200)
    with db.write() as s:
        outs = ingest(s, device.id, [run_at(0, x), run_at(50, x[50:150])])
    assert [(o.stored, o.duplicate) for o in outs] == [(200, 0), (0, 100)]


def test_gaps_recorded_and_filled(db, device):
    x = walk(1000)
    with db.write() as s:
        ingest(s, device.id, [run_at(0, x[:300]), run_at(500, x[500:])])
    with db.session() as s:
        (gap,) = ingest_repo.list_gaps(s, device.id)
        assert (gap.start_seq, gap.end_seq, gap.n_missing) == (300, 500, 200)
        assert gap.start_at == T0 + timedelta(seconds=300 / FS)
    with db.write() as s:  # a late chunk fills part of the gap
        ingest(s, device.id, [run_at(350, x[350:400])])
    with db.session() as s:
        assert [(g.start_seq, g.end_seq) for g in ingest_repo.list_gaps(s, device.id)] == [(300, 350), (400, 500)]
    with db.write() as s:
        ingest(s, device.id, [run_at(300, x[300:500])])
    with db.session() as s:
        assert s.scalar(select(func.count(IngestGap.id))) == 0
        assert np.array_equal(ingest_repo.load_frames(s, device.id, T0, T0 + timedelta(hours=1)).counts, x)
    with db.write() as s:  # streaming on after a radio dropout
        ingest(s, device.id, [run_at(1200, walk(100))])
    with db.session() as s:
        (gap,) = ingest_repo.list_gaps(s, device.id)
        assert (gap.start_seq, gap.end_seq) == (1000, 1200)
        assert gap.start_at == T0 + timedelta(seconds=1000 / FS)
        assert gap.end_at == T0 + timedelta(seconds=1200 / FS)


def test_numbering_resets_are_not_gaps_and_last_frame_at_never_moves_back(db, device):
    """Issue 12, item 2: a sequence jump the clock cannot account for is a reset (no gap), forwards or back."""
    x = walk(400)
    with db.write() as s:
        ingest(s, device.id, [run_at(10**9, x[:100], base_seq=10**9)])
    with db.write() as s:  # 10^12 frames within a second; then a lost second that really passed
        ingest(s, device.id, [ingest_repo.FrameRun(10**12, T0 + timedelta(seconds=2), x[100:200])])
        ingest(
            s, device.id, [ingest_repo.FrameRun(10**12 + 100 + 162, T0 + timedelta(seconds=2 + 262 / FS), x[200:300])]
        )
    with db.write() as s:  # far below everything stored, later in time (the non-append path)
        ingest(s, device.id, [ingest_repo.FrameRun(7, T0 + timedelta(seconds=9), x[300:350])])
    with db.write() as s:  # the next sequence number after that, stamped an hour earlier
        ingest(s, device.id, [ingest_repo.FrameRun(57, T0 - timedelta(hours=1), x[350:])])
    with db.session() as s:
        assert [(g.start_seq, g.end_seq) for g in ingest_repo.list_gaps(s, device.id)] == [(10**12 + 100, 10**12 + 262)]
        dev = s.get(Device, device.id)
        assert dev.last_seq == 10**12 + 361
        assert dev.last_frame_at == T0 + timedelta(seconds=9 + 49 / FS)
    assert not ingest_repo.is_reset(161, FS, 1.0) and ingest_repo.is_reset(10**12, FS, 1.0)
    assert not ingest_repo.is_reset(3 * 86400 * 162, FS, 3 * 86400.0)  # a board off for a weekend: a real gap
    assert ingest_repo.is_reset(10**9, FS, -5.0)


def test_concurrent_ingest_of_one_board_stores_once(db, device):
    from concurrent.futures import ThreadPoolExecutor

    x = walk(4000)

    def send(i: int) -> int:
        with db.write() as s:
            return ingest(s, device.id, [run_at(0, x)])[0].stored

    with ThreadPoolExecutor(4) as pool:
        stored = list(pool.map(send, range(4)))
    assert sorted(stored) == [0, 0, 0, 4000]


def test_calibration_versions_by_effective_time(db, device):
    doc = {
        "zero_counts": [511.5] * 6,
        "counts_per_mps2": [17.4] * 6,
        "misalignment_rad": 0.0,
        "separation_m": 0.1,
        "sampling_hz": 162.0,
    }
    with db.write() as s:
        v1 = calibration_repo.add_calibration(s, device.id, doc, effective_from=T0)
        v2 = calibration_repo.add_calibration(
            s, device.id, {**doc, "misalignment_rad": 0.02}, effective_from=T0 + timedelta(days=1)
        )
    assert (v1.version, v2.version) == (1, 2)
    with db.session() as s:
        assert calibration_repo.calibration_at(s, device.id, T0 - timedelta(seconds=1)) is None
        assert calibration_repo.calibration_at(s, device.id, T0 + timedelta(hours=5)).version == 1
        assert (
            calibration_repo.calibration_at(s, device.id, T0 + timedelta(days=2)).document["misalignment_rad"] == 0.02
        )
        assert [c.version for c in calibration_repo.calibration_history(s, device.id)] == [1, 2]


def test_assignments_over_time(db, device):
    with db.write() as s:
        alice = patients_repo.create_patient(s, "Alice")
        bob = patients_repo.create_patient(s, "Bob")
        devices_repo.assign_device(s, device.id, alice.id, T0)
        devices_repo.assign_device(s, device.id, bob.id, T0 + timedelta(days=3))
    with db.session() as s:
        assert devices_repo.patient_for_device_at(s, device.id, T0 - timedelta(hours=1)) is None
        assert devices_repo.patient_for_device_at(s, device.id, T0 + timedelta(days=1)) == alice.id
        assert devices_repo.patient_for_device_at(s, device.id, T0 + timedelta(days=4)) == bob.id
        (a,) = devices_repo.assignments_of_patient(s, alice.id, T0, T0 + timedelta(days=10))
        assert a.end_at == T0 + timedelta(days=3)


def test_api_keys_hashed_and_revocable(db, device):
    pepper = b"pepper"
    with db.write() as s:
        key, token = ingest_repo.create_api_key(s, pepper, device_id=device.id)
        assert token.split("_", 2)[2] not in key.secret_hash
    with db.session() as s:
        assert ingest_repo.authenticate_api_key(s, pepper, token).device_id == device.id
        assert ingest_repo.authenticate_api_key(s, pepper, token + "x") is None
        assert ingest_repo.authenticate_api_key(s, b"other", token) is None
        assert ingest_repo.authenticate_api_key(s, pepper, "garbage") is None
    with db.write() as s:
        assert ingest_repo.revoke_api_key(s, key.key_id)
    with db.session() as s:
        assert ingest_repo.authenticate_api_key(s, pepper, token) is None


def test_retention_purges_only_analysed_frames(db, device):
    x = walk(2048)
    with db.write() as s:
        ingest(s, device.id, [run_at(0, x)], chunk_frames=1024)
        first_end = T0 + timedelta(seconds=1024 / FS)
        assert ingest_repo.mark_analysed(s, device.id, T0, first_end) == 1
    with db.write() as s:
        assert ingest_repo.purge_analysed_frames(s, T0 + timedelta(days=1)) == 1
        assert ingest_repo.purge_analysed_frames(s, T0 + timedelta(days=1)) == 0
    with db.session() as s:
        frames = ingest_repo.load_frames(s, device.id, T0, T0 + timedelta(hours=1))
    assert frames.seq[0] == 1024 and len(frames.seq) == 1024


def test_cli_upgrade_register_key_purge(tmp_path, monkeypatch, capsys):
    from carewatch.cli import main

    monkeypatch.setenv("CAREWATCH_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.delenv("DATABASE_URL", raising=False)
    assert main(["db", "upgrade"]) == 0  # the default SQLite file under the data directory
    assert (tmp_path / "data" / "carewatch.sqlite").exists()
    assert main(["db", "status"]) == 0 and "current" in capsys.readouterr().out
    assert main(["device", "add", "--serial", "CW-9", "--radio-id", "99", "--with-key"]) == 0
    token = capsys.readouterr().out.split("api-key ")[1].strip()
    assert main(["device", "add", "--serial", "CW-9", "--radio-id", "99"]) == 2
    assert "already registered" in capsys.readouterr().err
    assert main(["device", "add", "--serial", "CW-10", "--radio-id", str(2**32)]) == 2
    assert "'--radio-id'" in capsys.readouterr().err  # the schema's rule, naming the option
    assert main(["apikey", "create", "--label", "gw-1"]) == 0
    gateway_token = capsys.readouterr().out.strip()
    assert main(["apikey", "create", "--device", "nope"]) == 2
    assert main(["db", "purge", "--days", "1"]) == 0
    from carewatch.settings import get_settings

    db = Database(get_settings().database_url)
    with db.session() as s:
        pepper = get_settings().pepper
        assert ingest_repo.authenticate_api_key(s, pepper, token).device_id is not None
        assert ingest_repo.authenticate_api_key(s, pepper, gateway_token).device_id is None
    db.dispose()
