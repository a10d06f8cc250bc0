"""The training program's pieces: building components from a config, the loops, evaluation
metrics, run files (eval.csv, summary.json), checkpoints and progress output."""
