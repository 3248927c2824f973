"""The ``abs-bench`` command: orchestration, captures, analysis, figures and the benchmark."""
