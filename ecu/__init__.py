"""The ECU: the discrete observers, the sliding-mode controller and the node that runs them on the bus."""

from dbc.native import use_compiled

__path__ = use_compiled(__name__, __path__)  # the mypyc build, when fresh (dbc/native.py)
