"""What a run leaves: captures decoded and checked, timing, traces, figures, summaries, results tables."""
