"""The two command-line tools, installed as ``leakyrnn-train`` and ``leakyrnn-walk``.

``train.py`` and ``walk.py`` at the top of a checkout are front doors to the same ``main``.
"""
