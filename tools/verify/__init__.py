"""``abs-bench verify``: the regulation-style test catalogue (``catalogue``) and its runner."""
