"""Nothing a user has stops working: a log written by wetbed 0.1 still replays, reports and plots."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

FIXTURES = Path(__file__).resolve().parent / "fixtures"


def test_a_log_of_version_0_1_replays_to_the_report_that_version_wrote(tmp_path, report_validator):
    """v0.1-distributed.mcap and v0.1-report.json: `wetbed run fixtures/v0.1-scenario.toml --mode
    distributed --log ... --report ...` at commit f3bb833, before the platform refactor."""
    shutil.copy(FIXTURES / "v0.1-distributed.mcap", tmp_path / "old.mcap")
    res = subprocess.run([sys.executable, "-m", "testbed", "replay", "old.mcap", "--report", "new.json",
                          "--plot", "old.png"], check=False, capture_output=True, text=True,
                         cwd=tmp_path, timeout=120)
    assert res.returncode == 0, res.stderr
    replayed = json.loads((tmp_path / "new.json").read_text())
    report_validator.validate(replayed)
    original = json.loads((FIXTURES / "v0.1-report.json").read_text())
    assert [r.pop("log") for r in replayed["rounds"]] == ["old.mcap"]
    [r.pop("log") for r in original["rounds"]]
    assert replayed == original
    assert (tmp_path / "old.png").stat().st_size > 10_000
    assert "satisfied 3/3" in res.stdout
