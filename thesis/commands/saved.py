"""What a run's or a grid's folder says about its settings, so that ``train.py --resume --logdir DIR``
needs nothing else: a run's checkpoint.pt holds its whole configuration, a grid's grid.json the
configuration its runs share and the values it varies.  A flag given beside --resume must agree with
them; --epochs may differ (a run carried on further)."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, fields, replace
from pathlib import Path

from leakyrnn.checkpoint import CheckpointError, load_checkpoint, write_json
from thesis.cli import format_value
from leakyrnn.training import RESUMABLE_CHANGES, TrainConfig, parse_dropout

GRID_FILE = "grid.json"


def write_grid_file(folder: Path, base: TrainConfig, varied: dict[str, list]) -> None:
    """Record in ``folder``, as a new grid begins there, its shared configuration and the values it varies."""
    folder.mkdir(parents=True, exist_ok=True)
    write_json({"base": asdict(base), "varied": varied}, folder / GRID_FILE)


def checkpoint_config(run_dir: Path) -> TrainConfig:
    """The configuration a run's checkpoint.pt was written with."""
    path = run_dir / "checkpoint.pt"
    try:
        return TrainConfig.from_dict(load_checkpoint(path, keys=("config",))["config"])
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"checkpoint {path} holds no configuration this version reads ({error})") from None


def saved_settings(folder: Path) -> tuple[TrainConfig, dict[str, list]] | None:
    """(the shared configuration, the grid's varied values) that ``folder`` holds: a run's ({} varied),
    a grid's from its grid.json (the epochs its runs were carried on to, where a resume extended them),
    or None where it holds neither (a folder not begun, an older grid)."""
    if os.path.lexists(folder / "checkpoint.pt"):
        return checkpoint_config(folder), {}
    if not (folder / GRID_FILE).is_file():
        return None
    try:
        saved = json.loads((folder / GRID_FILE).read_text(encoding="utf-8"))
        base, varied = TrainConfig.from_dict(saved["base"]), {name: list(values) for name, values in saved["varied"].items()}
    except (ValueError, TypeError, KeyError, AttributeError) as error:
        raise ValueError(f"--resume: {folder / GRID_FILE} is not a grid's record ({type(error).__name__})") from None
    epochs = [checkpoint_config(path.parent).epochs for path in folder.glob("*/checkpoint.pt")]
    return replace(base, epochs=max([base.epochs, *epochs])), varied


def _same(name: str, a, b) -> bool:
    return parse_dropout(a) == parse_dropout(b) if name == "dropout" else a == b


def adopt(folder: Path, given: dict, base: TrainConfig, varied: dict[str, list]) -> TrainConfig:
    """``base`` with the given --epochs; ValueError naming every given flag that contradicts ``folder``'s
    settings.  ``given`` maps a setting to the value given (a list for a LIST flag)."""
    wrong = []
    for name, value in given.items():
        values, saved = value if isinstance(value, list) else [value], varied.get(name, [getattr(base, name)])
        if name not in RESUMABLE_CHANGES and (len(values) != len(saved) or not all(map(_same, [name] * len(saved),
                                                                                values, saved))):
            wrong.append(f"--{name.replace('_', '-')} {','.join(map(format_value, values))} "
                         f"(it was made with {','.join(map(format_value, saved))})")
    if wrong:
        raise ValueError(f"--resume: {'; '.join(wrong)} contradicts {folder}; leave it out: --resume "
                         f"--logdir {folder} alone takes every setting from the folder (--epochs may extend it)")
    return replace(base, **{name: given[name] for name in RESUMABLE_CHANGES if name in given})


def existing_names(folder: Path, configs: list[TrainConfig]) -> dict[int, str]:
    """{index in ``configs``: the folder in ``folder`` already holding that run}, matched by configuration
    (all but --epochs), so a grid resumes runs whatever names they were given when it began."""
    found = {}
    held = [(checkpoint_config(path.parent), path.parent.name) for path in sorted(folder.glob("*/checkpoint.pt"))]
    for k, config in enumerate(configs):
        for saved, name in held:
            if all(getattr(saved, f.name) == getattr(config, f.name) for f in fields(TrainConfig)
                   if f.name not in RESUMABLE_CHANGES):
                found[k] = name
    return found
