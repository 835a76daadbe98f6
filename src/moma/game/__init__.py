"""moma.game."""
