"""moma.envs."""
