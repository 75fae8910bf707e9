"""Smoke test of ``xaer bench culture`` (figures are reported, never asserted)."""

from xaer.bench.culture import bench_culture
from xaer.commands.bench_culture import main


def test_bench_culture_runs(capsys):
    figures = bench_culture("medium", n=200, batch=1000)
    assert set(figures) == {"single", "batched", "build_s"}
    assert main(["--cultures", "easy", "--moves", "50", "--batch", "100"]) == 0
    assert "| easy |" in capsys.readouterr().out
