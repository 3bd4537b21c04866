"""railmr bring-up: CLI, launcher, in-process engine, MCAP recorder, replay and report."""
