"""Fall-detector evaluation on SisFall (Sucerquia et al., Sensors 2017).

Each file is one trial: falls ``F01``-``F15`` are positives, activities of
daily living ``D01``-``D19`` negatives; a file counts as detected when the
detector reports at least one fall in it.  The detector sees the average of
the two SisFall accelerometers, optionally clipped to ±``clip_g`` per axis
and sensor first to mimic our ±3 g board.  SisFall's 200 Hz are used as is.
The device is worn on the waist with its y axis pointing down (it reads
about -1 g standing), so every detector here gets
``upright_direction=SISFALL_UPRIGHT`` = (0, -1, 0): a property of how the
device is worn, like a calibration, not a fitted parameter.

The detector defaults are chosen from physics, not from SisFall; they are
the headline figures.  The only parameter chosen because of a SisFall
result is ``before_s`` in :data:`SISFALL_TUNED_PARAMS` (see
:mod:`carewatch.signal.falls`); :func:`leave_one_subject_out` reports
what such a choice is worth on a subject it was not made on.

Run ``python -m carewatch.bench.sisfall [ROOT]`` for the summary.
"""

from __future__ import annotations

import itertools
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from carewatch.bench.corpus import default_sisfall_root
from carewatch.readers import read_recording
from carewatch.signal.falls import FallDetector
from carewatch.signal.types import STANDARD_GRAVITY_MPS2

SISFALL_UPRIGHT = (0.0, -1.0, 0.0)
"""Board-frame up of the SisFall waist device when the wearer stands."""
FILE_PATTERN = re.compile(r"^(?P<code>[DF]\d\d)_(?P<subject>S[AE]\d\d)_(?P<trial>R\d\d)\.txt(\.gz)?$")
CLIP_SETTINGS = (3.0, None)
SISFALL_TUNED_PARAMS = {"before_s": 3.0}
"""Chosen after inspecting a SisFall miss (F10_SA01_R02: a slow fall while
sitting down is already tilted 66° in the default 1.5 s before-window)."""
LOSO_GRID = {"before_s": (1.5, 2.0, 3.0, 4.0)}
"""Values :func:`leave_one_subject_out` may choose from, per parameter."""


def sisfall_detector(**params) -> FallDetector:
    """A :class:`FallDetector` with ``params`` and the SisFall upright direction."""
    return FallDetector(**{"upright_direction": SISFALL_UPRIGHT, **params})


@dataclass(frozen=True)
class SisfallTrial:
    """One SisFall file reduced to what the detector needs.

    Attributes
    ----------
    name : str
        File stem, e.g. ``"F05_SA01_R04"``.
    code, subject, trial : str
        Activity code, subject id and trial id from the name.
    acc_mps2 : numpy.ndarray
        ``(n, 3)`` mean of the two accelerometers in m/s² (after clipping).
    sampling_hz : float
        200 Hz for SisFall.
    """

    name: str
    code: str
    subject: str
    trial: str
    acc_mps2: np.ndarray
    sampling_hz: float

    @property
    def is_fall(self) -> bool:
        """True for the fall codes F01-F15."""
        return self.code.startswith("F")


def find_trials(root: Path) -> list[Path]:
    """SisFall files under ``root`` (``.txt`` or ``.txt.gz``, one per trial).

    Parameters
    ----------
    root : Path
        Folder searched recursively.

    Returns
    -------
    list of Path
        Sorted by file name; where both a plain and a gzip copy exist, the
        plain one is used.
    """
    chosen: dict[str, Path] = {}
    for path in sorted(Path(root).rglob("*.txt*")):
        match = FILE_PATTERN.match(path.name)
        if match is None:
            continue
        stem = path.name.split(".")[0]
        if stem not in chosen or path.suffix == ".txt":
            chosen[stem] = path
    return [chosen[stem] for stem in sorted(chosen)]


def load_trials(root: Path, *, clip_g: float | None = 3.0) -> list[SisfallTrial]:
    """Read every SisFall trial under ``root`` and average its accelerometers.

    Parameters
    ----------
    root : Path
        SisFall folder.
    clip_g : float or None
        Clip each axis of each sensor to ±``clip_g`` g before averaging;
        None keeps the full range.

    Returns
    -------
    list of SisfallTrial
    """
    trials = []
    for path in find_trials(root):
        match = FILE_PATTERN.match(path.name)
        assert match is not None  # find_trials keeps only names of this pattern
        recording = read_recording(path, format="sisfall")
        samples = recording.samples
        if clip_g is not None:
            limit = clip_g * STANDARD_GRAVITY_MPS2
            samples = np.clip(samples, -limit, limit)
        trials.append(
            SisfallTrial(
                name=path.name.split(".")[0],
                code=match["code"],
                subject=match["subject"],
                trial=match["trial"],
                acc_mps2=samples.mean(axis=1),
                sampling_hz=recording.sampling_hz,
            )
        )
    return trials


def score_trials(trials: list[SisfallTrial], detector: FallDetector) -> dict:
    """Run ``detector`` on every trial and score the per-file predictions.

    Parameters
    ----------
    trials : list of SisfallTrial
    detector : FallDetector

    Returns
    -------
    dict
        ``files`` (per-file ``name``, ``code``, ``subject``, ``is_fall``,
        ``predicted``, ``events``), ``overall`` (``sensitivity``,
        ``specificity``, ``tp``, ``fn``, ``tn``, ``fp``) and ``by_code``
        (per code: ``n``, ``correct``, ``rate`` -- sensitivity for F codes,
        specificity for D codes -- and ``wrong`` file names).
    """
    files = []
    for trial in trials:
        falls = detector.detect(trial.acc_mps2, trial.sampling_hz).falls_
        files.append(
            {
                "name": trial.name,
                "code": trial.code,
                "subject": trial.subject,
                "is_fall": trial.is_fall,
                "predicted": bool(falls),
                "events": [fall.as_dict() for fall in falls],
            }
        )
    return {"files": files, "overall": _overall(files), "by_code": _by_code(files)}


def _rate(hits: int, total: int) -> float:
    """``hits / total``, NaN when ``total`` is 0."""
    return hits / total if total else math.nan


def _overall(files: list[dict]) -> dict:
    """Confusion counts, sensitivity and specificity over ``files``."""
    tp = sum(f["is_fall"] and f["predicted"] for f in files)
    fn = sum(f["is_fall"] and not f["predicted"] for f in files)
    tn = sum(not f["is_fall"] and not f["predicted"] for f in files)
    fp = sum(not f["is_fall"] and f["predicted"] for f in files)
    return {
        "sensitivity": _rate(tp, tp + fn),
        "specificity": _rate(tn, tn + fp),
        "tp": tp,
        "fn": fn,
        "tn": tn,
        "fp": fp,
    }


def _by_code(files: list[dict]) -> dict:
    """Per activity code: trials, correct decisions, rate and wrong files."""
    table = {}
    for code in sorted({f["code"] for f in files}):
        group = [f for f in files if f["code"] == code]
        wrong = [f["name"] for f in group if f["predicted"] != f["is_fall"]]
        table[code] = {
            "n": len(group),
            "correct": len(group) - len(wrong),
            "rate": _rate(len(group) - len(wrong), len(group)),
            "wrong": wrong,
        }
    return table


def evaluate_sisfall_falls(
    root: Path, *, clip_g: float | None = 3.0, detector: FallDetector | None = None, upright_direction=SISFALL_UPRIGHT
) -> dict:
    """Per-file fall detection on SisFall with sensitivity and specificity.

    Parameters
    ----------
    root : Path
        SisFall folder (subject sub-folders of ``.txt`` or ``.txt.gz``).
    clip_g : float or None
        Per-axis clipping in g applied to each sensor before averaging
        (3.0 mimics our board); None for the full sensor range.
    detector : FallDetector, optional
        Detector to evaluate (default parameters if omitted).  It is run with
        ``upright_direction`` in place of its own (a copy; ``detector`` is
        not changed).
    upright_direction : sequence of 3 float or None
        Board-frame up of the device; None keeps the detector's own.

    Returns
    -------
    dict
        As :func:`score_trials`, plus ``clip_g``.
    """
    params = {} if detector is None else dict(vars(detector))
    if upright_direction is not None:
        params["upright_direction"] = upright_direction
    detector = FallDetector(**params)
    result = score_trials(load_trials(root, clip_g=clip_g), detector)
    result["clip_g"] = clip_g
    return result


def _grid(grid: dict) -> list[dict]:
    """All parameter combinations, the ones closest to the defaults first."""
    defaults = vars(FallDetector())
    # Only numeric parameters are searched; the distance is in log ratios.

    def distance(params: dict) -> float:
        return sum(abs(math.log(v / defaults[k])) for k, v in params.items())

    combos = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    return sorted(combos, key=distance)


def _training_score(overall: dict) -> float:
    """Balanced accuracy; specificity alone when the training set has no falls."""
    rates = [r for r in (overall["sensitivity"], overall["specificity"]) if not math.isnan(r)]
    return sum(rates) / len(rates)


def leave_one_subject_out(trials: list[SisfallTrial], *, grid: dict | None = None) -> dict:
    """Choose parameters on all other subjects, test on the held-out one.

    Parameters
    ----------
    trials : list of SisfallTrial
    grid : dict, optional
        Parameter name -> candidate values (default :data:`LOSO_GRID`).  Ties
        in training score go to the combination closest to the physics
        defaults.

    Returns
    -------
    dict
        ``chosen`` (subject -> parameters chosen without it) and, over the
        pooled held-out predictions, ``files``, ``overall`` and ``by_code``.
    """
    combos = _grid(LOSO_GRID if grid is None else grid)
    chosen, held_out = {}, []
    for subject in sorted({t.subject for t in trials}):
        train = [t for t in trials if t.subject != subject]
        test = [t for t in trials if t.subject == subject]
        scores = [_training_score(score_trials(train, sisfall_detector(**p))["overall"]) for p in combos]
        best = combos[int(np.argmax(scores))]
        chosen[subject] = best
        held_out += score_trials(test, sisfall_detector(**best))["files"]
    return {"chosen": chosen, "files": held_out, "overall": _overall(held_out), "by_code": _by_code(held_out)}


def sisfall_report(root: Path | None = None) -> dict:
    """Default and SisFall-tuned detectors, plus LOSO, at ±3 g and unclipped.

    Parameters
    ----------
    root : Path, optional
        SisFall folder; default :func:`~carewatch.bench.corpus.default_sisfall_root`.

    Returns
    -------
    dict
        ``{clip_label: {"default": ..., "tuned": ..., "loso": ...}}`` with
        ``clip_label`` ``"clip 3 g"`` or ``"unclipped"``.
    """
    root = _root(root)
    report = {}
    for clip_g in CLIP_SETTINGS:
        trials = load_trials(root, clip_g=clip_g)
        label = "unclipped" if clip_g is None else f"clip {clip_g:g} g"
        report[label] = {
            "default": score_trials(trials, sisfall_detector()),
            "tuned": score_trials(trials, sisfall_detector(**SISFALL_TUNED_PARAMS)),
            "loso": leave_one_subject_out(trials),
        }
    return report


def _root(root: Path | None) -> Path:
    """``root``, or the SisFall folder beside the repository; error if neither."""
    root = default_sisfall_root() if root is None else Path(root)
    if root is None or not Path(root).is_dir():
        raise FileNotFoundError(
            f"SisFall folder not found: {root} (expected shared/data/sisfall beside the repository, or pass the folder)"
        )
    return Path(root)


def _percent(rate: float) -> str:
    return "n/a" if math.isnan(rate) else f"{100 * rate:.1f} %"


def format_result(title: str, result: dict) -> str:
    """Markdown summary of one result: overall rates, per-code errors, LOSO choices."""
    o = result["overall"]
    lines = [
        f"**{title}**: sensitivity {_percent(o['sensitivity'])} ({o['tp']}/{o['tp'] + o['fn']}), "
        f"specificity {_percent(o['specificity'])} ({o['tn']}/{o['tn'] + o['fp']})",
        "",
    ]
    wrong = {c: r for c, r in result["by_code"].items() if r["wrong"]}
    for code, row in wrong.items():
        kind = "false negatives" if code.startswith("F") else "false positives"
        lines.append(f"- {code} {row['correct']}/{row['n']} correct; {kind}: {', '.join(row['wrong'])}")
    if not wrong:
        lines.append("- no errors")
    for subject, params in result.get("chosen", {}).items():
        lines.append(f"- parameters chosen without {subject}: {params}")
    return "\n".join(lines)


def format_code_table(report: dict) -> str:
    """Markdown per-code table (F: sensitivity, D: specificity) for each setting."""
    columns = [(label, kind) for label in report for kind in report[label]]
    codes = sorted({c for label in report for c in report[label]["default"]["by_code"]})
    rows = [
        "| code | " + " | ".join(f"{label} {kind}" for label, kind in columns) + " |",
        "|---|" + "---:|" * len(columns),
    ]
    for code in codes:
        cells = []
        for label, kind in columns:
            row = report[label][kind]["by_code"].get(code)
            cells.append(f"{row['correct']}/{row['n']}" if row else "-")
        rows.append(f"| {code} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def format_overall_table(report: dict) -> str:
    """Markdown table of overall sensitivity and specificity per setting."""
    rows = [
        "| clipping | parameters | sensitivity | specificity | missed falls | false alarms |",
        "|---|---|---:|---:|---|---|",
    ]
    for label, results in report.items():
        for kind, result in results.items():
            o = result["overall"]
            missed = [f["name"] for f in result["files"] if f["is_fall"] and not f["predicted"]]
            alarms = [f["name"] for f in result["files"] if not f["is_fall"] and f["predicted"]]
            rows.append(
                f"| {label} | {kind} | {_percent(o['sensitivity'])} ({o['tp']}/{o['tp'] + o['fn']}) "
                f"| {_percent(o['specificity'])} ({o['tn']}/{o['tn'] + o['fp']}) "
                f"| {', '.join(missed) or '-'} | {', '.join(alarms) or '-'} |"
            )
    return "\n".join(rows)


def format_report(report: dict) -> str:
    """Markdown summary of :func:`sisfall_report`: overall table, every result, code table."""
    parts = [
        "SisFall falls, per file (default = physics parameters, the headline; tuned = "
        f"{SISFALL_TUNED_PARAMS}, chosen on SisFall; loso = leave one subject out):",
        "",
        format_overall_table(report),
        "",
    ]
    for label, results in report.items():
        for kind, result in results.items():
            parts += [format_result(f"[{label}] {kind}", result), ""]
    parts += ["Per activity code (F: falls detected, D: activities without alarm):", "", format_code_table(report)]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    """Print the SisFall summary for ``argv[0]`` (default: beside the repository)."""
    argv = sys.argv[1:] if argv is None else argv
    print(format_report(sisfall_report(Path(argv[0]) if argv else None)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
