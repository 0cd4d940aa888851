"""The code docs/own_model.md shows runs as shown: its blocks in order as one script in a fresh interpreter
(its model class pickles from ``__main__``, as a user's would).  tests/test_torch_integration.py checks
the same machinery piece by piece."""

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def python_blocks(text: str) -> str:
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "no Python block found"
    return "\n".join(blocks)


def test_own_model_runs_as_shown(tmp_path):
    text = (ROOT / "docs" / "own_model.md").read_text(encoding="utf-8")
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run([sys.executable, "-c", python_blocks(text)], capture_output=True, text=True,
                            cwd=tmp_path, env=environment)
    assert result.returncode == 0, result.stderr[-3000:]
