"""python -m daemon.report: saved runs -> metrics.csv, summary.md and the figure set."""

from pathlib import Path

from daemon.report import figures as F
from daemon.report.__main__ import main
from test_report_trace import synth_experiment


def test_cli(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(F, "_save", lambda fig, path: Path(path))  # build, don't render (speed)
    runs = [
        tr.to_npz(tmp_path / "runs" / f"{tr.subject}_{tr.method}.npz")
        for tr in synth_experiment("ABC", duration=10.0, latency_ms=0)
    ]
    runs += [synth_experiment("A", duration=10.0, latency_ms=100)[0].to_npz(tmp_path / "runs" / "lat.npz")]
    assert main([*map(str, runs), "--out", str(tmp_path / "out"), "--per-run", "--exclude", "C"]) == 0
    out = capsys.readouterr().out.split()
    names = [Path(p).name for p in out]
    assert names[:2] == ["metrics.csv", "summary.md"]
    assert "fig12_reversals_per_subject.png" in names and "sweep.png" in names
    assert names.count("forces.png") == len(runs)
    md = (tmp_path / "out" / "summary.md").read_text()
    assert "| A | proposed |" in md and "| C | conventional |" in md
    assert md.startswith("# Experiment summary\n\n6 runs")  # the tests: the runs at 0 ms
    assert "| proposed | 100 | off | 1 | 0 | 0 |" in md  # the sweep's table: every run
    assert len((tmp_path / "out" / "metrics.csv").read_text().splitlines()) == len(runs) + 1
