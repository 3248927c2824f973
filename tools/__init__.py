"""The ``abs-bench`` command: orchestration, captures, analysis, figures and the benchmark."""

from dbc.native import use_compiled

__path__ = use_compiled(__name__, __path__)  # the mypyc build, when fresh (dbc/native.py)
