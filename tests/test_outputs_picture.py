"""Each run folder holds outputs.png: the trained network's outputs over their targets, training patterns above
test patterns, drawn from the network its checkpoint.pt holds."""

import contextlib
import io

from PIL import Image

from thesis.commands import train


def test_a_run_and_each_run_of_a_grid_get_their_outputs_picture(tmp_path):
    flags = ["--epochs", "5", "--hidden", "6", "--eval-every", "5", "--plot-every", "0", "--no-progress"]
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert train.main([*flags, "--logdir", str(tmp_path / "run")]) == 0
        assert train.main([*flags, "--lr", "0.3,1", "--logdir", str(tmp_path / "grid")]) == 0
    pictures = [tmp_path / "run" / "outputs.png", *sorted((tmp_path / "grid").glob("*/outputs.png"))]
    assert len(pictures) == 3
    for path in pictures:
        width, height = Image.open(path).size
        assert height > width * 0.8  # the 8 training patterns' figure above the 8 test patterns'
