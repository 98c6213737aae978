import subprocess
import sys


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fieldkit", *args], capture_output=True, text=True)


def test_unknown_scenario_is_one_line_error():
    res = run_cli("simulate", "--scenario", "nope")
    assert res.returncode != 0
    assert "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == ["fieldkit: error: unknown scenario 'nope'; choose one of: paper, excitation, calm"]
