"""``twinrotor compare``: table files, a tuned controller from a config file, bad names."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from twinrotor.cli import main

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_compare_writes_markdown_csv_and_figures(tmp_path, capsys):
    out = tmp_path / "cmp"
    code = main(["compare", "--controllers", "cascade,cascade-plus", "--config",
                 str(CONFIGS / "pid.toml"), "--scenarios", "disturbance", "--out", str(out)])
    assert code == 0
    table = pd.read_csv(out / "comparison.csv")
    assert list(table.controller) == ["cascade", "cascade-plus", "pid (pid)"]
    # the paper's cascade has no integral action: a constant torque leaves an offset,
    # which cascade-plus removes (the condition where the variant is meant to help)
    rows = table.set_index("controller")
    settled = rows["rms_settled_psi"]
    assert settled["cascade"] > 100 * settled["cascade-plus"]
    assert (out / "compare_disturbance.png").stat().st_size > 10_000
    markdown = (out / "comparison.md").read_text()
    assert "### disturbance" in markdown and markdown in capsys.readouterr().out


def test_compare_rejects_unknown_names(tmp_path, capsys):
    assert main(["compare", "--controllers", "cascade,mpc", "--out", str(tmp_path / "o")]) == 2
    assert "unknown controller 'mpc'" in capsys.readouterr().err
    assert main(["compare", "--scenarios", "hover", "--out", str(tmp_path / "o")]) == 2
    assert "unknown scenario 'hover'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
