"""benchmarks/gpu_check.sh --cpu: the prepared accelerator check keeps working where CI runs (on the CPU)."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_gpu_check_script_passes_on_the_cpu(tmp_path):
    env = dict(os.environ, PYTHON=sys.executable, OUT=str(tmp_path))
    proc = subprocess.run(
        [
            "bash",
            os.path.join(ROOT, "benchmarks", "gpu_check.sh"),
            "--cpu",
            "--learn",
            "20",
            "--window",
            "10",
            "--sweep-steps",
            "200",
            "--seeds",
            "2",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "devices: TFRT_CPU_0" in proc.stdout or "devices: cpu" in proc.stdout.lower()
    result = json.load(open(tmp_path / "gpu_check_cpu.json"))
    assert result["ok"] and result["shared_sweep"]["both_done"]
    assert set(result["throughput"]) == {
        "td3-none 1 seed(s)",
        "td3-none 2 seed(s)",
        "darc-II 1 seed(s)",
        "darc-II 2 seed(s)",
    }
    assert all(v == 0.0 for v in result["update_vs_cpu"].values())  # the CPU against itself
