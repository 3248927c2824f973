"""``abs-bench bench``: the bench's own timing, every figure measured side by side in one run.

One module per measurement: ``floor`` (the transport's raw round trip: the responder),
``echo`` (the naive python-can + cantools peer), ``ecu_reaction`` (the real ``abs-ecu``),
all three driven and measured alike by ``roundtrip``; ``jitter`` (the plant's 1 ms cycle,
and cangen's), ``lockstep`` (steps per second per transport), ``step_cost`` (CPU time of
one ``EcuCore.step``), ``frame_profile`` (where ``EcuNode.handle``'s time goes), then
``report`` (table, targets, ``bench.json``) and ``suite`` (the order of it all).

This package's ``__init__`` imports nothing: the responders run as ``python -m
tools.benchmark.floor`` inside a slow QEMU guest, where every import costs seconds.
"""
