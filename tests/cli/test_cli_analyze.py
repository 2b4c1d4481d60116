"""``carewatch analyze`` / ``demo-analyze`` end to end, through the real console script."""

import json
import subprocess
import sys

import numpy as np
import pytest

from carewatch.bench.corpus import default_sisfall_root
from carewatch.cli import main

SISFALL = default_sisfall_root()


def carewatch(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "carewatch", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def pacing(tmp_path_factory):
    out = tmp_path_factory.mktemp("pacing")
    assert main(["simulate", "--scenario", "pacing", "--seed", "4", "--out-dir", str(out)]) == 0
    return out


@pytest.mark.slow
def test_analyze_writes_result_and_offline_report(pacing, tmp_path):
    result_path, report_path = tmp_path / "result.json", tmp_path / "report.html"
    run = carewatch(
        "analyze",
        str(pacing / "recording.csv"),
        "--calibration",
        str(pacing / "calibration.json"),
        "--out",
        str(result_path),
        "--report",
        str(report_path),
    )
    assert run.returncode == 0, run.stderr
    doc = json.loads(result_path.read_text())
    truth = json.loads((pacing / "truth.json").read_text())
    n = len(truth["speed"])
    assert doc["fs"] == 162.0 and doc["calibration"] == "file" and doc["method"] == "anchored"
    assert len(doc["t"]) == len(doc["speed"]) == len(doc["x"]) == len(doc["y"]) == len(doc["still"]) == n
    assert doc["x"][0] == 0.0 and doc["y"][0] == 0.0
    rmse = float(np.sqrt(np.mean((np.array(doc["speed"]) - np.array(truth["speed"])) ** 2)))
    assert rmse < 0.06
    assert doc["pattern"]["label"] == "pacing"
    assert len(doc["bouts"]) == len(truth["bouts"])
    html = report_path.read_text()
    assert "Plotly.newPlot" in html and '<script src="http' not in html
    assert "pacing" in html


@pytest.mark.slow
def test_analyze_nominal_calibration_warns(pacing, tmp_path):
    run = carewatch("analyze", str(pacing / "recording.csv"), "--out", str(tmp_path / "r.json"), "--output-hz", "5")
    assert run.returncode == 0, run.stderr
    assert "nominal" in run.stdout
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["calibration"] == "nominal" and doc["fs"] == 5.0


@pytest.mark.parametrize("method", ["none", "mean", "lowpass", "median", "heuristic"])
def test_analyze_every_paper_method(pacing, tmp_path, method):
    assert (
        main(
            [
                "analyze",
                str(pacing / "recording.csv"),
                "--calibration",
                str(pacing / "calibration.json"),
                "--method",
                method,
                "--out",
                str(tmp_path / "r.json"),
            ]
        )
        == 0
    )
    assert json.loads((tmp_path / "r.json").read_text())["heading"] == "beta"


def test_bad_inputs_exit_2_with_a_located_message(pacing, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    lines = (pacing / "recording.csv").read_text().splitlines()
    lines[500] = lines[500].replace(",", ",x", 1)
    bad.write_text("\n".join(lines) + "\n")
    assert main(["analyze", str(bad), "--out", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert "line 501" in err and "bad.csv" in err and "Traceback" not in err
    assert not (tmp_path / "r.json").exists()

    assert main(["analyze", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "r.json")]) == 2
    one_sensor_cal = tmp_path / "cal.json"
    cal = json.loads((pacing / "calibration.json").read_text())
    cal.update(zero_counts=cal["zero_counts"][:3], counts_per_mps2=cal["counts_per_mps2"][:3])
    one_sensor_cal.write_text(json.dumps(cal))
    assert (
        main(
            [
                "analyze",
                str(pacing / "recording.csv"),
                "--calibration",
                str(one_sensor_cal),
                "--out",
                str(tmp_path / "r.json"),
            ]
        )
        == 2
    )
    assert "sensor" in capsys.readouterr().err
    assert (
        main(
            [
                "analyze",
                str(pacing / "recording.csv"),
                "--method",
                "median",
                "--heading",
                "fused",
                "--out",
                str(tmp_path / "r.json"),
            ]
        )
        == 2
    )
    assert main(["analyze", str(pacing / "recording.csv"), "--output-hz", "0", "--out", str(tmp_path / "r.json")]) == 2


@pytest.mark.skipif(SISFALL is None, reason="shared/data/sisfall not found")
def test_analyze_sisfall_fall(tmp_path):
    run = carewatch(
        "analyze",
        str(SISFALL / "SA01" / "F01_SA01_R01.txt.gz"),
        "--format",
        "sisfall",
        "--out",
        str(tmp_path / "f.json"),
    )
    assert run.returncode == 0, run.stderr
    doc = json.loads((tmp_path / "f.json").read_text())
    assert doc["fs"] == 200.0 and len(doc["events"]) == 1 and doc["events"][0]["type"] == "fall"
    assert doc["heading_source"] == "gyro"  # SisFall's device has a gyroscope: the body mount turns with it


@pytest.mark.slow
def test_demo_analyze(tmp_path):
    run = carewatch("demo-analyze", "--out-dir", str(tmp_path), "--scenarios", "fall", "lapping", "--board", "imu")
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "fall-report.html").exists() and (tmp_path / "lapping-result.json").exists()
    assert "truth pattern lapping  estimated lapping" in run.stdout
    assert "falls 1/1" in run.stdout


@pytest.mark.skipif(SISFALL is None, reason="shared/data/sisfall not found")
def test_a_long_walk_without_rest_is_flagged(tmp_path):
    assert (
        main(
            [
                "analyze",
                str(SISFALL / "SE01" / "D01_SE01_R01.txt.gz"),
                "--format",
                "sisfall",
                "--out",
                str(tmp_path / "w.json"),
            ]
        )
        == 0
    )
    assert any("without a rest" in w for w in json.loads((tmp_path / "w.json").read_text())["warnings"])
