"""``import twinrotor`` (every CLI start) stays free of the slow SciPy modules.

scipy.signal alone takes about 1.5 s to import on the 2-core CI machine, more than the
whole 60 s run of the CLI; identification imports it (and scipy.optimize) when it runs.
"""

from __future__ import annotations

import subprocess
import sys


def test_import_twinrotor_and_the_cli_leaves_the_slow_scipy_modules_to_identify():
    code = ("import sys, twinrotor, twinrotor.cli\n"
            "print(sorted(m for m in ('scipy.signal', 'scipy.optimize') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_twinrotor_simulate_does_not_import_pandas(tmp_path):
    """pandas (0.2-0.4 s to import) is not needed to write a run's files: pyarrow's
    ``pa.array`` and ``pa.table`` would import it to look for pandas objects."""
    out = str(tmp_path / "r")
    code = ("import sys\nfrom twinrotor.cli import main\n"
            f"main(['simulate', '--duration', '2', '--no-plots', '--out', {out!r}])\n"
            "print('pandas' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "False"
    assert (tmp_path / "r" / "trajectory.parquet").stat().st_size > 0
