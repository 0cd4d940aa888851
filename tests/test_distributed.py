"""A grid sharded over two local torchrun processes (gloo) equals the grid run in one process."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from thesis.commands import train  # noqa: E402

GRID = ["--epochs", "12", "--lr", "0.1,0.3,1", "--eval-every", "4", "--plot-every", "0", "--no-progress"]


def test_two_process_sweep_matches_one_process(tmp_path):
    sharded, single = tmp_path / "sharded", tmp_path / "single"
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
    ranks = subprocess.Popen([*torchrun, str(ROOT / "train.py"), *GRID, "--logdir", str(sharded)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert train.main([*GRID, "--logdir", str(single)]) == 0  # one process: this one, meanwhile
        stdout, stderr = ranks.communicate(timeout=300)
    finally:
        ranks.kill()
        ranks.wait()
    assert ranks.returncode == 0, stderr[-2000:]
    assert stdout.count("# figure8: lr") == 1  # only rank 0 writes the report
    assert (sharded / "table.md").read_text() == (single / "table.md").read_text()
    runs = sorted(p.name for p in sharded.iterdir() if p.is_dir())
    assert runs == sorted(p.name for p in single.iterdir() if p.is_dir()) and len(runs) == 3
    for run in runs:
        a = json.loads((sharded / run / "summary.json").read_text())
        b = json.loads((single / run / "summary.json").read_text())
        assert a["final_train_error"] == b["final_train_error"]
