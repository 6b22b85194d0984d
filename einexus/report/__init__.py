"""Tables and figures, computed from per-pair result files and recorded runs, never typed in."""
