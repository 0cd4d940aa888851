"""The thesis's applications, on top of the library (``leakyrnn``) and the simulator (``biped``).

The command-line tools behind ``train.py`` and ``walk.py`` (``thesis.commands``), the studies that
reproduce its figures and tables as presets (``thesis.studies``), their claims and the report that
judges them (``thesis.claims``, ``thesis.report``), comparison grids and their pictures, the CLI
helpers, torchrun sharding, the walker's fine-tuning and its robustness bench.  It imports both
``leakyrnn`` and ``biped``; neither imports it (docs/architecture.md).
"""
