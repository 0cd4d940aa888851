"""The package as a user installs it: a wheel (not the checkout) into a fresh environment ships the
library, the bundled walker and the two commands, leakyrnn-train and leakyrnn-walk."""

import json
import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_wheel_installs_the_library_the_walker_and_both_commands(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--wheel-dir", str(wheels),
                    str(ROOT)], check=True, cwd=tmp_path)
    (wheel,) = wheels.glob("leakyrnn-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "biped/networks/walker.pt" in names and "thesis/commands/train.py" in names
    assert not any(name.startswith(("tests/", "bench/")) or name in ("train.py", "walk.py") for name in names)

    # A fresh environment without pip of its own; torch and the other dependencies are
    # borrowed from this one through a path file (a .pth line adds a directory, not its .pth files,
    # so an editable install of the checkout does not come along).
    env_dir = tmp_path / "env"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True)
    python = env_dir / "bin" / "python"
    own_site = Path(subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                   capture_output=True, text=True, check=True).stdout.strip())
    (own_site / "borrowed.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet", "--no-deps",
                    str(wheel)], check=True)

    work = tmp_path / "elsewhere"  # no checkout on the path
    work.mkdir()
    environment = {**os.environ, "PYTHONPATH": "", "LEAKYRNN_THREADS": "1",
                   "LEAKYRNN_DISABLE_KERNEL": "1"}  # the torch loops: no kernels to compile in the new place
    # The library comes from the installed package, and so does the bundled walker, which loads (walking
    # it would first compile the biped's numba loops anew in this place: tests/test_walk_cli.py walks it).
    where = subprocess.run([python, "-c", "import leakyrnn, biped; print(leakyrnn.__file__, biped.__file__); "
                            "from thesis.commands.walk import BUNDLED_NETWORK as path; "
                            "from biped.closed_loop import load_network; load_network(path); print(path)"],
                           capture_output=True, text=True, cwd=work, env=environment)
    assert where.returncode == 0, where.stderr
    library, walker = where.stdout.splitlines()
    assert str(ROOT) not in library and str(own_site) in library
    assert str(ROOT) not in walker and str(own_site) in walker

    train = subprocess.run([env_dir / "bin" / "leakyrnn-train", "--epochs", "3", "--eval-every", "3",
                            "--plot-every", "0", "--no-progress", "--logdir", "run"],
                           capture_output=True, text=True, cwd=work, env=environment)
    assert train.returncode == 0, train.stderr
    assert json.loads((work / "run" / "summary.json").read_text())["epochs_run"] == 3
    for command, flags in (("leakyrnn-train", ["--epochs", "0"]), ("leakyrnn-walk", ["--seconds", "1e9"])):
        bad = subprocess.run([env_dir / "bin" / command, *flags], capture_output=True, text=True, cwd=work,
                             env=environment)
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
        assert bad.stderr.startswith(f"{command}: error:"), bad.stderr  # the command's own name
