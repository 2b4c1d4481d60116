"""The seeded simulated corpus used by the accuracy benchmark and tests."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

SCENARIOS = ("direct", "pacing", "lapping", "random", "none", "fall", "sit", "lie", "mixed")
GAITS = ("steps", "smooth")
VARIANT = "hard"
"""The simulator's demanding variant (:data:`carewatch.sim.scenarios.VARIANTS`)."""
HELD_OUT_SEED_BASE = 5000
"""The reported corpus: seeds from here on were never looked at while choosing
parameters (development used seed bases 1, 1000 and 2000)."""


@dataclass(frozen=True)
class CorpusItem:
    scenario: str
    gait: str
    seed: int
    variant: str = VARIANT

    @property
    def name(self) -> str:
        return f"{self.scenario}-{self.gait}-{self.seed}"


def corpus(seeds_per_case: int = 3, seed_base: int = HELD_OUT_SEED_BASE, variant: str = VARIANT) -> list[CorpusItem]:
    """Every scenario with both gaits, ``seeds_per_case`` seeds each, in the simulator's ``variant``."""
    return [
        CorpusItem(scenario, gait, seed_base + 100 * i + k, variant)
        for i, scenario in enumerate(SCENARIOS)
        for gait in GAITS
        for k in range(seeds_per_case)
    ]


def shared_data_root(name: str) -> Path | None:
    """``shared/data/NAME`` beside the repository (as laid out for developers and CI)."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent.parent / "shared" / "data" / name
        if (parent / "pyproject.toml").exists() and candidate.is_dir():
            return candidate
    return None


def default_sisfall_root() -> Path | None:
    return shared_data_root("sisfall")
