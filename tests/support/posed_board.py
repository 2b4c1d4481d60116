"""A simulated board that lies still in a chosen orientation (or is being handled), live on a radio link.

It writes the board's radio frames in real time into a pseudo-terminal, with
the demo's seeded radio loss and corruption (``carewatch.ingest.simdevice``),
so a real ``carewatch gateway`` reads them as it reads a USB radio dongle and
stores what arrives: the whole ingest path of the demo.  ``errors`` holds
the board's true offsets, gains and misalignment
(:class:`carewatch.sim.board.BoardErrors`), which a calibration should find.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from carewatch.ingest.simdevice import SEND_PERIOD_S, PtyLink, frame_bytes
from carewatch.signal.types import STANDARD_GRAVITY_MPS2
from carewatch.sim.board import BoardErrors

HANDLING_MPS2 = 3.0
"""Standard deviation of the hand's accelerations while the board is being turned."""


def up_vector(orientation: str) -> np.ndarray:
    """The unit vector of the board axis pointing up in ``+x`` … ``-z``."""
    v = np.zeros(3)
    v["xyz".index(orientation[1])] = 1.0 if orientation[0] == "+" else -1.0
    return v


class PosedBoard:
    """Streams frames to ``link`` (a new pty) from :meth:`start` until :meth:`close`; starts out being handled.

    ``loss_rate`` and ``corrupt_rate`` may be changed while it streams (poor reception).
    """

    def __init__(
        self,
        link: Path,
        *,
        radio_id: int,
        seed: int = 0,
        fs: float = 162.0,
        boot: int = 0,
        loss_rate: float = 0.02,
        corrupt_rate: float = 0.005,
        n_sensors: int = 2,
    ) -> None:
        self.radio_id, self.seed, self.fs, self.boot = radio_id, seed, fs, boot
        self.loss_rate, self.corrupt_rate, self.n_sensors = loss_rate, corrupt_rate, n_sensors
        self.rng = np.random.default_rng(seed)
        self.errors = BoardErrors.draw(n_sensors, self.rng)
        self.up, self.moving = up_vector("+z"), True
        self.sent = self.lost = self.corrupted = 0
        self.link = PtyLink(link)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="posed-board", daemon=True)

    def start(self) -> PosedBoard:
        """Switch the board on: frames from now on, in real time."""
        self._thread.start()
        return self

    def pose(self, orientation: str) -> None:
        """Lay the board still with ``orientation``'s axis up."""
        self.up, self.moving = up_vector(orientation), False

    def handle(self) -> None:
        """Pick the board up (it moves until the next :meth:`pose`)."""
        self.moving = True

    def _counts(self, n: int) -> np.ndarray:
        force = np.tile(STANDARD_GRAVITY_MPS2 * self.up, (n, self.n_sensors, 1))
        if self.moving:
            force = force + self.rng.normal(0.0, HANDLING_MPS2, force.shape)
        return self.errors.to_counts(force, self.rng).reshape(n, 3 * self.n_sensors)

    def _run(self) -> None:
        t0, block = time.monotonic(), 0
        while not self._stop.wait(SEND_PERIOD_S):
            n = int((time.monotonic() - t0) * self.fs) - self.sent
            if n <= 0:
                continue
            data, result = frame_bytes(
                self._counts(n),
                radio_id=self.radio_id,
                seed=(self.seed << 32) + block,
                start_seq=self.sent,
                boot=self.boot,
                loss_rate=self.loss_rate,
                corrupt_rate=self.corrupt_rate,
            )
            self.link.write(data)
            self.sent += n
            self.lost += result.lost
            self.corrupted += result.corrupted
            block += 1

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)
        self.link.close()
