"""The benches' bars fail the bench when missed (``--check``, the default)."""

from __future__ import annotations

import argparse

import pytest

from bench._common import Bars, add_check_option


def test_a_missed_bar_exits_1_with_check_and_only_prints_without(capsys):
    bars = Bars()
    assert bars.check("ATE ratio", 0.4, 1.0)
    assert not bars.check("time ratio", 1.6, 0.8)
    assert bars.check("IoU", 0.7, 0.6, at_most=False)
    bars.finish(enforce=False)
    out = capsys.readouterr().out
    assert "bar time ratio: 1.6 <= 0.8  MISSED" in out and "bars: 2 of 3 met" in out
    with pytest.raises(SystemExit) as exc:
        bars.finish(enforce=True)
    assert exc.value.code == "missed: time ratio (--no-check to only print)"  # exit status 1


def test_check_is_on_by_default():
    ap = argparse.ArgumentParser()
    add_check_option(ap)
    assert ap.parse_args([]).check is True
    assert ap.parse_args(["--no-check"]).check is False


def test_a_short_sequence_keeps_each_tools_run_of_median_time():
    from bench.bench_baselines import _median_run

    runs = [{"s_per_frame": 0.34, "ate_cm": 1.0}, {"s_per_frame": 0.25, "ate_cm": 2.0},
            {"s_per_frame": 0.29, "ate_cm": 3.0}]  # fmt: skip
    pick = _median_run(runs)
    assert pick["s_per_frame"] == 0.29 and pick["ate_cm"] == 3.0  # the whole run, not a mix
    assert pick["runs_s_per_frame"] == [0.34, 0.25, 0.29]
    assert _median_run(runs[:2])["s_per_frame"] == 0.25  # an even count: the lower middle
    assert _median_run([None]) is None  # a tool that did not run (no Open3D)
