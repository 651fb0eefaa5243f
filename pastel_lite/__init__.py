"""pastel_lite: PASTEL, preference-aligned decision-tree policies, small enough to read."""
