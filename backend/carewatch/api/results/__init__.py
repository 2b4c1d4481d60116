"""Results of a patient: speed history, bouts with trajectories, events, daily summaries, raw acceleration."""
