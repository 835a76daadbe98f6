"""moma.tabular."""
