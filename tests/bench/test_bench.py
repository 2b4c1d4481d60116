"""The benchmarks run and print what they promise (numbers are checked by the benches themselves)."""

import pytest

from carewatch.bench.accuracy import CONFIGURATIONS, run_accuracy_bench
from carewatch.bench.speed import foot_over_body, format_speed, run_speed_bench
from carewatch.cli import main


@pytest.mark.slow
def test_accuracy_bench_ranks_the_default_first():
    report = run_accuracy_bench(seeds_per_case=1, seed_base=1, progress=lambda _: None)
    table = report["markdown"][0]
    for method, heading in CONFIGURATIONS:
        assert f"| {method if heading is None else method + '+' + heading} |" in table
    figures = report["simulated"]
    ours, paper = figures["anchored"], figures["heuristic"]
    assert ours["speed_rmse_mps"] < paper["speed_rmse_mps"] / 3
    assert ours["bout_disparity_median"] < paper["bout_disparity_median"]
    # the default sees turns, not circles: the laps (a sixth of the corpus) read as straight walks
    assert ours["pattern_accuracy"] >= 0.8
    assert figures["anchored+fused"]["pattern_accuracy"] >= 0.9  # the rigid trunk's circles, seen
    assert ours["fall_sensitivity"] == 1.0 and ours["fall_specificity"] == 1.0
    imu_foot = figures["foot: IMU board"]
    assert imu_foot["bout_disparity_median"] < 0.01 and imu_foot["pattern_accuracy"] >= 0.9
    assert imu_foot["bout_speed_median_rel_error"] < 0.1
    assert "| foot: two-accelerometer board |" in table and "not modelled" in table


def test_speed_bench_reports_rate_and_memory():
    rows = run_speed_bench(hours_list=(0.1,), progress=lambda _: None)
    assert rows[0]["samples"] == int(0.1 * 3600 * 162)
    assert rows[0]["x_real_time"] > 100 and rows[0]["peak_rss_mib"] > 0
    assert "× real time" in format_speed(rows)


@pytest.mark.slow
def test_bench_cli(capsys, tmp_path):
    assert (
        main(
            [
                "bench",
                "accuracy",
                "--seeds",
                "1",
                "--seed-base",
                "7",
                "--no-sisfall",
                "--no-foot",
                "--json",
                str(tmp_path / "a.json"),
            ]
        )
        == 0
    )
    assert "| anchored |" in capsys.readouterr().out
    assert (tmp_path / "a.json").exists()


def test_bench_all_summary_of_a_pipeline_run():
    from carewatch.bench.all import summary_markdown

    rows = run_speed_bench(hours_list=(0.05,), progress=lambda _: None)
    table = summary_markdown({"machine": "test", "date": "today", "pipeline": rows})
    assert "| pipeline, 0.05 h of 162 Hz two-sensor data |" in table and "× real time" in table


def test_the_speed_bench_states_the_slippers_time_over_the_bodys():
    rows = [
        {"hours": 24.0, "method": "anchored", "seconds": 5.0, "cpu_seconds": 4.0},
        {"hours": 24.0, "method": "zupt", "seconds": 20.0, "cpu_seconds": 18.0},
        {"hours": 1.0, "method": "zupt", "seconds": 1.0, "cpu_seconds": 1.0},
    ]
    (line,) = foot_over_body(rows)  # only the length timed with both
    assert "24 h" in line and "4.0 × wall" in line and "4.5 × CPU" in line and "target ≤ 4 ×" in line
