"""A grid sharded over two local torchrun processes (gloo) equals the grid run in one process."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GRID = ["--epochs", "12", "--lr", "0.1,0.3,1", "--eval-every", "4", "--no-progress"]


def test_two_process_sweep_matches_one_process(tmp_path):
    sharded, single = tmp_path / "sharded", tmp_path / "single"
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
    result = subprocess.run([*torchrun, str(ROOT / "train.py"), *GRID, "--logdir", str(sharded)],
                            capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.count("# figure8: lr") == 1  # only rank 0 writes the report
    subprocess.run([sys.executable, str(ROOT / "train.py"), *GRID, "--logdir", str(single)],
                   check=True, capture_output=True, cwd=ROOT, timeout=300)
    assert (sharded / "table.md").read_text() == (single / "table.md").read_text()
    runs = sorted(p.name for p in sharded.iterdir() if p.is_dir())
    assert runs == sorted(p.name for p in single.iterdir() if p.is_dir()) and len(runs) == 3
    for run in runs:
        a = json.loads((sharded / run / "summary.json").read_text())
        b = json.loads((single / run / "summary.json").read_text())
        assert a["final_train_error"] == b["final_train_error"]
