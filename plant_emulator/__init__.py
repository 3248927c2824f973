"""The plant emulator: wheel, vehicle, tyre, brake and sensors as a pure step, and its node."""

from dbc.native import use_compiled

__path__ = use_compiled(__name__, __path__)  # the mypyc build, when fresh (dbc/native.py)
