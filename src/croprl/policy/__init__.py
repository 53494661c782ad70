"""A trained policy: its run's config read back (`run_config`), its checkpoints (`checkpoint`), and
the actor loaded as a controller (`controller`)."""
