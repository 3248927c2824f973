"""Exception types for user mistakes, caught once in ``tools.cli``."""


class BenchError(Exception):
    """A bad argument, a missing interface or file, an unreadable capture: printed as one line."""
